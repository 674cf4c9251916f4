//! CLOCK_MONOTONIC deadlines and the real-time thread's OS setup (priority, memory, CPU).

/// Nanoseconds on CLOCK_MONOTONIC (a vDSO call: no syscall, no allocation).
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Waits until the absolute CLOCK_MONOTONIC time `deadline_ns`.
///
/// Hybrid wait: `clock_nanosleep(TIMER_ABSTIME)` to `deadline - spin_ns`, then spin on the
/// clock for the last `spin_ns`. `spin_ns = 0` is a pure sleep. Returns the wake-up time.
/// Interrupted sleeps (EINTR) are resumed: the deadline is absolute, so no drift accumulates.
pub fn sleep_until(deadline_ns: u64, spin_ns: u64) -> u64 {
    let sleep_to = deadline_ns.saturating_sub(spin_ns);
    if now_ns() < sleep_to {
        let ts = libc::timespec {
            tv_sec: (sleep_to / 1_000_000_000) as libc::time_t,
            tv_nsec: (sleep_to % 1_000_000_000) as libc::c_long,
        };
        // Bounded: each retry happens only on a signal, and the deadline does not move.
        for _ in 0..64 {
            // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
            let rc = unsafe {
                libc::clock_nanosleep(
                    libc::CLOCK_MONOTONIC,
                    libc::TIMER_ABSTIME,
                    &ts,
                    std::ptr::null_mut(),
                )
            };
            if rc != libc::EINTR {
                break;
            }
        }
    }
    let mut now = now_ns();
    // The spin phase is bounded by `spin_ns` of wall-clock time.
    while now < deadline_ns {
        std::hint::spin_loop();
        now = now_ns();
    }
    now
}

/// Linux thread id of the calling thread.
pub fn gettid() -> i32 {
    // SAFETY: gettid has no preconditions.
    unsafe { libc::syscall(libc::SYS_gettid) as i32 }
}

/// What the real-time setup achieved; failures are warnings, never errors.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RtSetupReport {
    /// SCHED_FIFO priority in effect, if it was requested and granted.
    pub fifo_priority: Option<i32>,
    /// Whether `mlockall(MCL_CURRENT | MCL_FUTURE)` succeeded.
    pub memory_locked: bool,
    /// CPU the thread is pinned to, if requested and granted.
    pub cpu: Option<usize>,
    /// Human-readable warnings for each request that was refused.
    pub warnings: Vec<String>,
}

/// Applies the optional real-time settings to the calling thread; never fails.
pub fn setup_rt_thread(
    priority: Option<i32>,
    lock_memory: bool,
    cpu: Option<usize>,
) -> RtSetupReport {
    let mut rep = RtSetupReport::default();
    if let Some(prio) = priority {
        let param = libc::sched_param {
            sched_priority: prio,
        };
        // SAFETY: `param` is valid; pid 0 means the calling thread.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc == 0 {
            rep.fifo_priority = Some(prio);
        } else {
            rep.warnings.push(format!(
                "SCHED_FIFO priority {prio} refused ({}); running with normal scheduling \
                 (run as root or grant CAP_SYS_NICE / an rtprio limit)",
                std::io::Error::last_os_error()
            ));
        }
    }
    if lock_memory {
        // SAFETY: plain syscall, no pointers.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            rep.memory_locked = true;
        } else {
            rep.warnings.push(format!(
                "mlockall refused ({}); pages may be swapped (raise the memlock limit)",
                std::io::Error::last_os_error()
            ));
        }
    }
    if let Some(c) = cpu {
        // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET bounds-checks via the index.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if c < 8 * std::mem::size_of::<libc::cpu_set_t>() {
                libc::CPU_SET(c, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
            } else {
                -1
            }
        };
        if rc == 0 {
            rep.cpu = Some(c);
        } else {
            rep.warnings.push(format!(
                "pinning to CPU {c} refused ({}); the thread may migrate",
                std::io::Error::last_os_error()
            ));
        }
    }
    rep
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleep_until_reaches_deadline() {
        let start = now_ns();
        let woke = sleep_until(start + 2_000_000, 50_000);
        assert!(woke >= start + 2_000_000);
        // A deadline in the past returns at once.
        let again = sleep_until(start, 0);
        assert!(again >= woke);
    }

    #[test]
    fn setup_never_fails() {
        let rep = setup_rt_thread(None, false, Some(0));
        assert!(rep.cpu == Some(0) || !rep.warnings.is_empty());
        assert!(gettid() > 0);
    }
}
