//! Real-time set-up of the loop thread, and the absolute-time clock it sleeps on.
//!
//! Everything here degrades gracefully: on a development machine without the privileges the
//! loop still runs, and the report says what was and was not granted.

use std::fmt;
use std::fs::File;
use std::io::Write;

/// What the operating system granted the loop thread.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtReport {
    /// SCHED_FIFO priority obtained, or why not.
    pub sched_fifo: Result<i32, String>,
    /// Whether all current and future memory was locked (`mlockall`), or why not.
    pub mlockall: Result<(), String>,
    /// The CPU the loop thread was pinned to, or why not; `None`: no CPU was asked for.
    pub affinity: Option<Result<usize, String>>,
    /// The loop thread's timer slack [ns] that was set, or why not.
    pub timer_slack_ns: Result<u64, String>,
    /// Whether `/dev/cpu_dma_latency` is held at 0 us (no deep C-states), or why not.
    pub cpu_dma_latency: Result<(), String>,
}

impl Default for RtReport {
    fn default() -> Self {
        fn no<T>() -> Result<T, String> {
            Err("not requested".to_string())
        }
        RtReport {
            sched_fifo: no(),
            mlockall: no(),
            affinity: None,
            timer_slack_ns: no(),
            cpu_dma_latency: no(),
        }
    }
}

impl fmt::Display for RtReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fn show<T: fmt::Display>(r: &Result<T, String>) -> String {
            match r {
                Ok(v) => v.to_string(),
                Err(e) => format!("refused ({e})"),
            }
        }
        write!(f, "SCHED_FIFO {}", show(&self.sched_fifo))?;
        write!(
            f,
            ", mlockall {}",
            show(&self.mlockall.clone().map(|()| "ok"))
        )?;
        match &self.affinity {
            Some(a) => write!(f, ", cpu {}", show(a))?,
            None => write!(f, ", cpu unpinned")?,
        }
        write!(
            f,
            ", timer slack {}",
            show(&self.timer_slack_ns.clone().map(|n| format!("{n} ns")))
        )?;
        write!(
            f,
            ", cpu_dma_latency {}",
            show(&self.cpu_dma_latency.clone().map(|()| "0 us"))
        )
    }
}

impl RtReport {
    /// True when every requested real-time property was granted.
    pub fn fully_granted(&self) -> bool {
        self.sched_fifo.is_ok()
            && self.mlockall.is_ok()
            && self.affinity.as_ref().is_none_or(|a| a.is_ok())
    }
}

/// Holds `/dev/cpu_dma_latency` at 0 while alive (as cyclictest does), so idle CPUs do not
/// enter deep C-states between periods.
#[derive(Debug)]
pub struct DmaLatencyGuard {
    _file: File,
}

fn errno_string() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Process-wide part: lock memory and hold the DMA latency request. Call before the loop
/// thread starts.
pub fn prepare_process(report: &mut RtReport) -> Option<DmaLatencyGuard> {
    // SAFETY: mlockall takes flags only.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    report.mlockall = if rc == 0 { Ok(()) } else { Err(errno_string()) };
    match File::options().write(true).open("/dev/cpu_dma_latency") {
        Ok(mut f) => match f.write_all(&0i32.to_ne_bytes()) {
            Ok(()) => {
                report.cpu_dma_latency = Ok(());
                Some(DmaLatencyGuard { _file: f })
            }
            Err(e) => {
                report.cpu_dma_latency = Err(e.to_string());
                None
            }
        },
        Err(e) => {
            report.cpu_dma_latency = Err(e.to_string());
            None
        }
    }
}

/// Thread part: run on the calling thread (the loop thread) before its first period.
/// `priority: None` skips SCHED_FIFO (lockstep runs are not real-time, and a FIFO thread
/// that waits by yielding could starve a normal-priority peer on its core).
pub fn prepare_thread(priority: Option<i32>, cpu: Option<usize>, report: &mut RtReport) {
    // 1 ns timer slack: the kernel's default 50 us slack shows up directly as lateness.
    // SAFETY: prctl with integer arguments.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0) };
    report.timer_slack_ns = if rc == 0 { Ok(1) } else { Err(errno_string()) };

    report.affinity = cpu.map(|cpu| pin_to_cpu(0, cpu));

    let Some(priority) = priority else {
        return;
    };
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: valid thread handle and parameter struct.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    report.sched_fifo = if rc == 0 {
        Ok(priority)
    } else {
        let why = std::io::Error::from_raw_os_error(rc).to_string();
        // Kernels with CONFIG_RT_GROUP_SCHED refuse SCHED_FIFO in a cgroup without RT budget.
        // (Set-up, before the first period: reading /proc here is fine.)
        Err(if rc == libc::EPERM {
            match crate::notify::rt_budget::explain() {
                Some(cause) => format!("{why}; {cause}"),
                None => format!("{why}; no RT privilege or no RT budget in this cgroup"),
            }
        } else {
            why
        })
    };
}

/// Pins a process or thread (`pid` 0: the calling thread) to one CPU.
pub fn pin_to_cpu(pid: libc::pid_t, cpu: usize) -> Result<usize, String> {
    if cpu >= 8 * std::mem::size_of::<libc::cpu_set_t>() {
        return Err(format!("cpu {cpu} out of range"));
    }
    // SAFETY: cpu_set_t is plain data and `cpu` is within its size (checked above).
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(pid, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
            Ok(cpu)
        } else {
            Err(errno_string())
        }
    }
}

/// Number of CPUs this process may run on.
pub fn available_cpus() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}
