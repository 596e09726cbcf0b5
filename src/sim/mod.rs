//! `slung sim`: the closed loop in process, with no network (paper section 4).
