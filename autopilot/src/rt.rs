//! The control thread on real hardware: real-time scheduling, locked memory, and a pacer for
//! a board whose IMU has no data-ready line.
//!
//! [`enable_realtime`] asks for SCHED_FIFO on the calling thread and `mlockall`; where the
//! process may not (not root, RLIMIT_RTPRIO 0, RLIMIT_MEMLOCK too small) each refusal is a
//! warning for the log, never a failure: the loop still flies, with more jitter.
//!
//! The pacer for a board without a data-ready line is `kestrel_linux_board::pacer::Pacer`.

use std::io;

/// The control thread's SCHED_FIFO priority: AP_HAL_Linux's main-loop priority (its timer,
/// UART and RC-input threads sit above it at 13-15, its I/O thread below at 10).
pub const MAIN_PRIORITY: i32 = 12;

/// The calling thread to SCHED_FIFO at `priority` (1..=99 on Linux) and all the process's
/// memory locked, present and future. Returns a warning per refusal; empty when both took.
pub fn enable_realtime(priority: i32) -> Vec<String> {
    let mut warnings = Vec::new();
    if let Err(w) = fifo(priority) {
        warnings.push(w);
    }
    // SAFETY: mlockall takes flags only and touches no memory of ours.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        let e = io::Error::last_os_error();
        warnings.push(format!(
            "mlockall refused ({e}); memory stays pageable, a page fault can stall the loop \
             (RLIMIT_MEMLOCK {}; raise it with `ulimit -l unlimited` or run as root)",
            limit(libc::RLIMIT_MEMLOCK)
        ));
    }
    warnings
}

/// SCHED_FIFO at `priority` for the calling thread, or why not.
fn fifo(priority: i32) -> Result<(), String> {
    // SAFETY: plain queries of the policy's range.
    let (min, max) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    if !(min..=max).contains(&priority) {
        return Err(format!(
            "SCHED_FIFO priority {priority} is outside {min}..={max}; the control thread \
             keeps the normal scheduler"
        ));
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pid 0 is the calling thread on Linux; `param` outlives the call.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
        return Ok(());
    }
    let e = io::Error::last_os_error();
    // SAFETY: geteuid cannot fail.
    let euid = unsafe { libc::geteuid() };
    Err(fifo_refusal(&e, euid, limit(libc::RLIMIT_RTPRIO), priority))
}

/// The warning for a refused SCHED_FIFO: what was refused and what would allow it.
fn fifo_refusal(e: &io::Error, euid: u32, rtprio: String, priority: i32) -> String {
    let why = if e.raw_os_error() == Some(libc::EPERM) {
        if euid == 0 {
            "root without CAP_SYS_NICE (a container?)".to_owned()
        } else {
            format!(
                "not root and RLIMIT_RTPRIO is {rtprio} (needs {priority}: `ulimit -r {priority}` \
                 or limits.conf rtprio)"
            )
        }
    } else {
        format!("RLIMIT_RTPRIO {rtprio}")
    };
    format!(
        "SCHED_FIFO {priority} refused ({e}): {why}; the control thread keeps the normal scheduler"
    )
}

/// A resource limit's soft value, for a warning.
fn limit(resource: libc::__rlimit_resource_t) -> String {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `r` is a valid rlimit to write.
    if unsafe { libc::getrlimit(resource, &mut r) } != 0 {
        return "unknown".to_owned();
    }
    if r.rlim_cur == libc::RLIM_INFINITY {
        "unlimited".to_owned()
    } else {
        r.rlim_cur.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_priority_outside_the_range_is_a_warning_not_a_failure() {
        let w = fifo(1000).unwrap_err();
        assert!(w.contains("outside 1..=99"), "{w}");
        // SAFETY: a query.
        assert_eq!(unsafe { libc::sched_getscheduler(0) }, libc::SCHED_OTHER);
    }

    #[test]
    fn a_refusal_says_what_would_allow_it() {
        let eperm = io::Error::from_raw_os_error(libc::EPERM);
        let w = fifo_refusal(&eperm, 1000, "0".into(), 50);
        assert!(w.contains("not root and RLIMIT_RTPRIO is 0"), "{w}");
        assert!(w.contains("ulimit -r 50"), "{w}");
        let w = fifo_refusal(&eperm, 0, "0".into(), 50);
        assert!(w.contains("CAP_SYS_NICE"), "{w}");
    }
}
