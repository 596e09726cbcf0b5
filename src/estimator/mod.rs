//! State estimation from motion capture (paper section 5.1): per-body filtered
//! differentiation, outlier gating, dropout handling and latency compensation. Builds on
//! `model`.
