//! A pacer for a board whose IMU has no data-ready line: absolute deadlines on CLOCK_MONOTONIC
//! (`clock_nanosleep` with TIMER_ABSTIME), one period apart, so the loop does not drift by
//! the time each step took. A deadline already passed is an overrun; one missed by a whole
//! period or more (a long stall) starts the schedule again from now instead of running the
//! missed periods back to back.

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
}
