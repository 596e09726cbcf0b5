//! `fly --realtime` (and `demo --realtime`): raise fly's threads (the control thread and
//! the async runtime's I/O workers) to the real-time policy SCHED_FIFO at priority
//! [`FIFO_PRIORITY`], where the OS permits (Linux/Unix with CAP_SYS_NICE or an `rtprio`
//! limit ≥ it). Where it does not, the thread stays at normal priority and the caller
//! warns, once, naming why. Through the `thread-priority` crate (pthread_setschedparam).

/// SCHED_FIFO priority of fly's threads [1–99]: above normal threads, below the kernel's
/// interrupt threads (50), so that the network stack still runs first.
pub const FIFO_PRIORITY: u8 = 40;

/// Raise the calling thread to SCHED_FIFO [`FIFO_PRIORITY`]; `Err` says why not.
pub fn raise_current_thread() -> Result<(), String> {
    #[cfg(unix)]
    {
        use thread_priority::unix::{
            set_thread_priority_and_policy, thread_native_id, RealtimeThreadSchedulePolicy,
            ThreadSchedulePolicy,
        };
        use thread_priority::{ThreadPriority, ThreadPriorityValue};
        let value = ThreadPriorityValue::try_from(FIFO_PRIORITY)
            .map_err(|e| format!("priority {FIFO_PRIORITY}: {e}"))?;
        set_thread_priority_and_policy(
            thread_native_id(),
            ThreadPriority::Crossplatform(value),
            ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
        )
        .map_err(|e| {
            format!(
                "cannot set SCHED_FIFO {FIFO_PRIORITY}: {e:?} (it needs CAP_SYS_NICE, or an rtprio limit: `ulimit -r` ≥ {FIFO_PRIORITY}, /etc/security/limits.conf)"
            )
        })
    }
    #[cfg(not(unix))]
    {
        Err("real-time priority is supported on Unix only".into())
    }
}

/// Whether the calling thread runs under SCHED_FIFO (false where it cannot be told).
pub fn current_thread_is_fifo() -> bool {
    #[cfg(unix)]
    {
        use thread_priority::unix::{
            thread_native_id, thread_schedule_policy_param, RealtimeThreadSchedulePolicy,
            ThreadSchedulePolicy,
        };
        matches!(
            thread_schedule_policy_param(thread_native_id()),
            Ok((
                ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
                _
            ))
        )
    }
    #[cfg(not(unix))]
    {
        false
    }
}
