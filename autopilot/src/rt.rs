//! The control thread on real hardware: real-time scheduling, locked memory, and a pacer for
//! a board whose IMU has no data-ready line.
//!
//! [`enable_realtime`] asks for SCHED_FIFO on the calling thread and `mlockall`; where the
//! process may not (not root, RLIMIT_RTPRIO 0, RLIMIT_MEMLOCK too small) each refusal is a
//! warning for the log, never a failure: the loop still flies, with more jitter.
//!
//! [`Pacer`] sleeps to absolute deadlines on CLOCK_MONOTONIC (`clock_nanosleep` with
//! TIMER_ABSTIME), one period apart, so the loop does not drift by the time each step took. A
//! deadline already passed is an overrun; one missed by a whole period or more (a long stall)
//! starts the schedule again from now instead of running the missed periods back to back.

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

/// CLOCK_MONOTONIC, ns: the clock the pacer sleeps on (a board paced by it tells its
/// `monotonic()` from it too, µs = ns / 1000).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid timespec to write; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until `deadline_ns` on CLOCK_MONOTONIC, on through signals.
fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is valid; no remaining time is asked for with TIMER_ABSTIME.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if r != libc::EINTR {
            return;
        }
    }
}

/// What one [`Pacer::wait`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// The deadline this tick was for, ns on CLOCK_MONOTONIC.
    pub deadline_ns: u64,
    /// How late the wait returned after it, ns (0 when the sleep was on time to the ns).
    pub late_ns: u64,
    /// The deadline had already passed when the wait was called.
    pub overrun: bool,
    /// It had passed by a period or more: the schedule restarted from now.
    pub resynced: bool,
}

/// The deadline arithmetic of [`Pacer`], on times handed in (so it is tested without a
/// clock).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    period_ns: u64,
    next_ns: u64,
}

/// What to do for the next tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Due {
    /// Sleep until this deadline.
    Sleep(u64),
    /// The deadline passed at `deadline` (late by less than a period): go now, the next
    /// deadline stays on the grid.
    Late(u64),
    /// The deadline passed by a period or more: go now, the grid restarts one period after
    /// `now`, and the missed periods are skipped (not run back to back).
    Resync(u64),
}

impl Schedule {
    /// A schedule whose first deadline is one period after `now_ns`.
    pub fn new(period_ns: u64, now_ns: u64) -> Schedule {
        let period_ns = period_ns.max(1);
        Schedule {
            period_ns,
            next_ns: now_ns + period_ns,
        }
    }

    /// Takes the next deadline at `now_ns`.
    pub fn due(&mut self, now_ns: u64) -> Due {
        let deadline = self.next_ns;
        if now_ns < deadline {
            self.next_ns += self.period_ns;
            Due::Sleep(deadline)
        } else if now_ns - deadline < self.period_ns {
            self.next_ns += self.period_ns;
            Due::Late(deadline)
        } else {
            self.next_ns = now_ns + self.period_ns;
            Due::Resync(deadline)
        }
    }
}

/// Paces a loop at a fixed period on CLOCK_MONOTONIC's absolute deadlines.
#[derive(Debug, Clone)]
pub struct Pacer {
    schedule: Schedule,
    overruns: u64,
    resyncs: u64,
}

impl Pacer {
    /// A pacer of `period_us`, its first deadline one period from now.
    pub fn new(period_us: u64) -> Pacer {
        Pacer {
            schedule: Schedule::new(period_us.max(1) * 1000, monotonic_ns()),
            overruns: 0,
            resyncs: 0,
        }
    }

    /// Waits for the next deadline (returns at once if it passed).
    pub fn wait(&mut self) -> Tick {
        let due = self.schedule.due(monotonic_ns());
        let (deadline_ns, overrun, resynced) = match due {
            Due::Sleep(d) => {
                sleep_until(d);
                (d, false, false)
            }
            Due::Late(d) => (d, true, false),
            Due::Resync(d) => (d, true, true),
        };
        self.overruns += u64::from(overrun);
        self.resyncs += u64::from(resynced);
        Tick {
            deadline_ns,
            late_ns: monotonic_ns().saturating_sub(deadline_ns),
            overrun,
            resynced,
        }
    }

    /// Deadlines that had passed when waited for, since the start.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Stalls of a period or more after which the schedule restarted.
    pub fn resyncs(&self) -> u64 {
        self.resyncs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_stay_on_the_grid_whatever_each_step_took() {
        // 2.5 ms; the work takes 0.1 to 2.4 ms: every deadline is k periods from the start.
        let mut s = Schedule::new(2_500_000, 1_000);
        let mut now = 1_000;
        for k in 1..=100u64 {
            now += 100_000 + (k * 37_000) % 2_300_000;
            let Due::Sleep(d) = s.due(now) else {
                panic!("step {k} late at {now}")
            };
            assert_eq!(d, 1_000 + k * 2_500_000);
            now = d;
        }
    }

    #[test]
    fn a_late_step_runs_at_once_and_the_next_deadline_keeps_the_grid() {
        let mut s = Schedule::new(2_500_000, 0);
        assert_eq!(s.due(3_000_000), Due::Late(2_500_000));
        // Next on the grid, not 2.5 ms after the late start.
        assert_eq!(s.due(3_100_000), Due::Sleep(5_000_000));
    }

    #[test]
    fn a_long_stall_resyncs_instead_of_bursting() {
        let mut s = Schedule::new(2_500_000, 0);
        // 10 ms stall past the first deadline: four periods missed.
        assert_eq!(s.due(12_500_000), Due::Resync(2_500_000));
        // The next one is a period after the stall's end, not the missed ones back to back.
        assert_eq!(s.due(12_600_000), Due::Sleep(15_000_000));
        assert_eq!(s.due(15_000_100), Due::Sleep(17_500_000));
    }

    #[test]
    fn the_pacer_sleeps_to_its_deadline_on_the_real_clock() {
        // One short period only: timing figures are the loop_jitter benchmark's.
        let mut p = Pacer::new(2_000);
        let t0 = monotonic_ns();
        let tick = p.wait();
        assert!(!tick.overrun);
        assert!(monotonic_ns() >= tick.deadline_ns);
        assert!(tick.deadline_ns > t0);
    }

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
