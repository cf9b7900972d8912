//! `eha-rtt-bench`: command -> sample round trips between two processes, four ways side by
//! side in one run: iceoryx2 (the `ShmRig` client against an echo server speaking the
//! lockstep protocol) blocking on events at once (spin 0) and with the hybrid spin-then-block
//! wait on both sides, and a Unix datagram socket pair (the same 32-byte exchange) with a
//! blocking `recv` and with the same spin-then-block (non-blocking `recv` polled, then a
//! blocking one). Then the lockstep closed loop through `ShmRig` and a real `eha-sim`, with
//! and without spinning, and the same loop in process for reference. Timing belongs here,
//! never in tests.

use std::io::{BufRead, BufReader};
use std::os::fd::{AsRawFd, FromRawFd};
use std::os::unix::net::UnixDatagram;
use std::process::{Child, Command as Process, ExitCode, Stdio};
use std::time::{Duration, Instant};

use clap::Parser;
use eha_hal::msg::{CommandKind, CommandMsg, SAMPLE_VALID, SampleMsg, TruthMsg};
use eha_hal::pacing::RigPacing;
use eha_hal::shm::protocol::{self, ServiceNames};
use eha_hal::shm::{ShmConfig, ShmMode, ShmRig, wait};
use eha_hal::{Actuator, Lifecycle, PositionSensor, Rig};
use eha_sim::{InProcessRig, SimRigConfig};
use iceoryx2::port::listener::ListenerWaitError;

#[derive(Debug, Parser)]
#[command(name = "eha-rtt-bench")]
struct Cli {
    /// Measured round trips per transport.
    #[arg(long, default_value_t = 20_000)]
    round_trips: usize,
    /// Round trips before measuring.
    #[arg(long, default_value_t = 1_000)]
    warmup: usize,
    /// Simulated seconds of the closed-loop runs.
    #[arg(long, default_value_t = 20.0)]
    sim_seconds: f64,
    /// Spin window of the hybrid waits, on both sides [us].
    #[arg(long, value_name = "US", default_value_t = protocol::DEFAULT_SPIN.as_micros() as u64,
          value_parser = clap::value_parser!(u64).range(1..=protocol::MAX_SPIN.as_micros() as u64))]
    spin_us: u64,
    /// Pin this process to CPU C and every echo server and simulator to CPU S (the same CPU
    /// for the worst case of spinning); default: let the scheduler place them.
    #[arg(long, value_name = "C,S", value_parser = parse_cpus)]
    cpus: Option<Cpus>,
    /// Internal: run as the iceoryx2 echo server of this instance.
    #[arg(long, hide = true)]
    echo_iox: Option<String>,
    /// Internal: run as the Unix datagram echo server on this inherited descriptor.
    #[arg(long, hide = true)]
    echo_uds_fd: Option<i32>,
    /// Internal: the echo server's spin window [us].
    #[arg(long, hide = true, default_value_t = 0)]
    echo_spin_us: u64,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let echo_spin = Duration::from_micros(cli.echo_spin_us);
    let result = if let Some(instance) = &cli.echo_iox {
        echo_iceoryx(instance, echo_spin)
    } else if let Some(fd) = cli.echo_uds_fd {
        echo_uds(fd, echo_spin)
    } else {
        bench(&cli)
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("eha-rtt-bench: {e}");
            ExitCode::FAILURE
        }
    }
}

type BoxError = Box<dyn std::error::Error>;

#[derive(Debug, Clone, Copy)]
struct Cpus {
    client: usize,
    peers: usize,
}

fn parse_cpus(s: &str) -> Result<Cpus, String> {
    let bad = || format!("{s:?}: expected two CPU numbers C,S such as 0,1");
    let (c, p) = s.split_once(',').ok_or_else(bad)?;
    let cpu = |x: &str| {
        x.trim()
            .parse::<usize>()
            .ok()
            .filter(|&n| n < libc::CPU_SETSIZE as usize)
            .ok_or_else(bad)
    };
    Ok(Cpus {
        client: cpu(c)?,
        peers: cpu(p)?,
    })
}

/// CPU of the echo servers and simulators, when pinned.
static PEER_CPU: std::sync::OnceLock<usize> = std::sync::OnceLock::new();

/// Pins process `pid` (0: this one) to `cpu`.
fn pin(pid: libc::pid_t, cpu: usize) -> Result<(), BoxError> {
    // SAFETY: an all-zero cpu_set_t is the empty set; CPU_SET stays within it (cpu checked
    // against CPU_SETSIZE when parsed); sched_setaffinity reads the set we pass.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(pid, core::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc != 0 {
        return Err(format!("pinning to CPU {cpu}: {}", std::io::Error::last_os_error()).into());
    }
    Ok(())
}

/// Round trips per turn of each transport.
const BLOCK: usize = 500;

/// One way of doing the command -> sample exchange with an echo process.
enum Transport {
    Iceoryx {
        /// Boxed: a `ShmRig` is some 5 kB of port state.
        rig: Box<ShmRig>,
        echo: Child,
    },
    Uds {
        sock: UnixDatagram,
        wait: wait::HybridWait,
        next_seq: u64,
        echo: Child,
    },
}

impl Transport {
    fn iceoryx(exe: &std::path::Path, tag: &str, spin: Duration) -> Result<Self, BoxError> {
        let instance = format!("rttbench_{tag}_{}", std::process::id());
        let echo = spawn_ready(
            Process::new(exe)
                .arg("--echo-iox")
                .arg(&instance)
                .arg("--echo-spin-us")
                .arg(spin.as_micros().to_string()),
        )?;
        let mut rig = connect(&instance, spin)?;
        rig.configure()?;
        rig.activate()?;
        Ok(Transport::Iceoryx {
            rig: Box::new(rig),
            echo,
        })
    }

    fn uds(exe: &std::path::Path, spin: Duration) -> Result<Self, BoxError> {
        let (mine, theirs) = UnixDatagram::pair()?;
        let fd = theirs.as_raw_fd();
        // SAFETY: clears close-on-exec on a descriptor we own, so the child inherits it.
        if unsafe { libc::fcntl(fd, libc::F_SETFD, 0) } != 0 {
            return Err(std::io::Error::last_os_error().into());
        }
        let echo = spawn_ready(
            Process::new(exe)
                .arg("--echo-uds-fd")
                .arg(fd.to_string())
                .arg("--echo-spin-us")
                .arg(spin.as_micros().to_string()),
        )?;
        drop(theirs);
        Ok(Transport::Uds {
            sock: mine,
            wait: wait::HybridWait::new(spin),
            next_seq: 0,
            echo,
        })
    }

    /// One timed exchange.
    fn round_trip(&mut self, buf: &mut [u8; 64]) -> Result<Duration, BoxError> {
        match self {
            Transport::Iceoryx { rig, .. } => {
                let t0 = Instant::now();
                rig.write(1.0)?;
                if let Some(p) = rig.rig_pacing() {
                    p.await_period()?;
                }
                let s = rig.read()?;
                let dt = t0.elapsed();
                std::hint::black_box(s);
                Ok(dt)
            }
            Transport::Uds {
                sock,
                wait,
                next_seq,
                ..
            } => {
                let cmd = CommandMsg {
                    seq: *next_seq,
                    volts: 1.0,
                    kind: 0,
                    serial: 0,
                };
                let t0 = Instant::now();
                sock.send(&encode_command(&cmd))?;
                let len = recv_hybrid(sock, buf, wait)?;
                let dt = t0.elapsed();
                let s = decode_sample(&buf[..len]).ok_or("short datagram")?;
                if s.seq != *next_seq + 1 {
                    return Err(
                        format!("uds echo: expected seq {}, got {}", *next_seq + 1, s.seq).into(),
                    );
                }
                *next_seq += 1;
                Ok(dt)
            }
        }
    }

    /// Stops the echo process and waits for it.
    fn finish(self) -> Result<(), BoxError> {
        match self {
            Transport::Iceoryx { mut rig, mut echo } => {
                rig.shutdown()?;
                drop(rig);
                wait_exit(&mut echo)
            }
            Transport::Uds { sock, mut echo, .. } => {
                let shutdown = CommandMsg {
                    seq: 0,
                    volts: 0.0,
                    kind: CommandKind::Shutdown as u32,
                    serial: 0,
                };
                sock.send(&encode_command(&shutdown))?;
                wait_exit(&mut echo)
            }
        }
    }
}

fn bench(cli: &Cli) -> Result<(), BoxError> {
    let n = cli.round_trips.max(1);
    let total = n + cli.warmup;
    let spin = Duration::from_micros(cli.spin_us);
    let exe = std::env::current_exe()?;
    if let Some(cpus) = cli.cpus {
        pin(0, cpus.client)?;
        let _ = PEER_CPU.set(cpus.peers);
    }
    println!(
        "round trip command -> sample between two processes, {n} round trips after {} warm-up, \
         hybrid spin window {} us on both sides, {}",
        cli.warmup,
        cli.spin_us,
        match cli.cpus {
            Some(c) => format!("client on CPU {}, peers on CPU {}", c.client, c.peers),
            None => "not pinned".to_string(),
        }
    );

    // All four echo servers run at once and the transports take turns in blocks, so all see
    // the same machine load.
    let hybrid = format!("spin {} us, then block", cli.spin_us);
    let names = [
        "iceoryx2 ShmRig, block (spin 0)".to_string(),
        format!("iceoryx2 ShmRig, {hybrid}"),
        "unix datagram, blocking recv".to_string(),
        format!("unix datagram, {hybrid}"),
    ];
    let mut transports = [
        Transport::iceoryx(&exe, "block", Duration::ZERO)?,
        Transport::iceoryx(&exe, "hybrid", spin)?,
        Transport::uds(&exe, Duration::ZERO)?,
        Transport::uds(&exe, spin)?,
    ];
    let mut times: [Vec<Duration>; 4] = std::array::from_fn(|_| Vec::with_capacity(total));
    let mut buf = [0u8; 64];
    while times[0].len() < total {
        let block = BLOCK.min(total - times[0].len());
        for (t, out) in transports.iter_mut().zip(times.iter_mut()) {
            for _ in 0..block {
                out.push(t.round_trip(&mut buf)?);
            }
        }
    }
    for t in transports {
        t.finish()?;
    }

    let stats: Vec<Stats> = times.iter().map(|t| Stats::of(&t[cli.warmup..])).collect();
    Stats::header();
    for (name, s) in names.iter().zip(&stats) {
        s.print(name);
    }
    let ratio = |a: &Stats, b: &Stats, what: &str| {
        println!(
            "  {what:<44} p50 {:.2}, p99 {:.2}, max {:.2}",
            a.p50 / b.p50,
            a.p99 / b.p99,
            a.max / b.max
        );
    };
    println!("ratios (below 1: iceoryx2 faster)");
    ratio(
        &stats[0],
        &stats[2],
        "iceoryx2 / unix datagram, both blocking:",
    );
    ratio(
        &stats[1],
        &stats[3],
        "iceoryx2 / unix datagram, both hybrid:",
    );
    ratio(
        &stats[1],
        &stats[2],
        "iceoryx2 hybrid / unix datagram blocking:",
    );

    // Closed loop through a real eha-sim, without and with spinning.
    let periods = (cli.sim_seconds / 1e-3).round() as u64;
    println!();
    println!(
        "lockstep closed loop, P law, {periods} periods of 1 ms ({:.1} simulated s)",
        cli.sim_seconds
    );
    Stats::header();
    for (label, window) in [("block (spin 0)", Duration::ZERO), (&*hybrid, spin)] {
        let run = closed_loop_with_sim(&exe, window, periods)?;
        run.per_period
            .print(&format!("ShmRig <-> eha-sim, {label}"));
        println!(
            "  {:.1} simulated s per wall s ({:.0} periods/s); CPU per period: client {:.1} us, \
             eha-sim {:.1} us; client waits that blocked: {:.1} %",
            cli.sim_seconds / run.wall.as_secs_f64(),
            periods as f64 / run.wall.as_secs_f64(),
            run.client_cpu.as_secs_f64() * 1e6 / periods as f64,
            run.sim_cpu.as_secs_f64() * 1e6 / periods as f64,
            100.0 * run.blocked_waits as f64 / periods as f64,
        );
    }
    let mut local = InProcessRig::new(SimRigConfig::default())?;
    let (wall, _) = closed_loop(&mut local, periods)?;
    println!(
        "  same loop in process (InProcessRig): {:.1} simulated s per wall s",
        cli.sim_seconds / wall.as_secs_f64()
    );
    Ok(())
}

fn connect(instance: &str, spin: Duration) -> Result<ShmRig, BoxError> {
    Ok(ShmRig::connect(ShmConfig {
        instance: instance.to_string(),
        mode: ShmMode::Lockstep,
        resolution_m: 1e-7,
        connect_timeout: Duration::from_secs(10),
        sample_timeout: Duration::from_secs(2),
        max_volts: 10.0,
        spin,
    })?)
}

/// What one closed-loop run through `eha-sim` cost.
struct LoopRun {
    wall: Duration,
    per_period: Stats,
    /// CPU time of this process (all threads) during the loop.
    client_cpu: Duration,
    /// CPU time of the simulator process over its whole life.
    sim_cpu: Duration,
    /// Waits of the client that blocked on the event (`ShmRig::blocked_waits`).
    blocked_waits: u64,
}

fn closed_loop_with_sim(
    exe: &std::path::Path,
    spin: Duration,
    periods: u64,
) -> Result<LoopRun, BoxError> {
    let sim_exe = exe.with_file_name("eha-sim");
    let instance = format!("rttbench_sim_{}_{}", spin.as_micros(), std::process::id());
    let children_before = cpu_time(libc::RUSAGE_CHILDREN);
    let mut sim = spawn_ready(Process::new(&sim_exe).args([
        "--instance",
        &instance,
        "--mode",
        "lockstep",
        "--spin-us",
        &spin.as_micros().to_string(),
    ]))?;
    let mut rig = connect(&instance, spin)?;
    let self_before = cpu_time(libc::RUSAGE_SELF);
    let (wall, rtts) = closed_loop(&mut rig, periods)?;
    let client_cpu = cpu_time(libc::RUSAGE_SELF).saturating_sub(self_before);
    let blocked_waits = rig.blocked_waits();
    rig.shutdown()?;
    drop(rig);
    wait_exit(&mut sim)?;
    Ok(LoopRun {
        wall,
        per_period: Stats::of(&rtts),
        client_cpu,
        sim_cpu: cpu_time(libc::RUSAGE_CHILDREN).saturating_sub(children_before),
        blocked_waits,
    })
}

/// User plus system time of `who` (`RUSAGE_SELF` or `RUSAGE_CHILDREN`, the waited-for ones).
fn cpu_time(who: libc::c_int) -> Duration {
    // SAFETY: an all-zero rusage is valid, and getrusage only writes into it.
    let mut ru: libc::rusage = unsafe { core::mem::zeroed() };
    // SAFETY: `ru` is a valid, writable rusage.
    if unsafe { libc::getrusage(who, &mut ru) } != 0 {
        return Duration::ZERO;
    }
    let tv = |t: libc::timeval| {
        Duration::from_secs(t.tv_sec as u64) + Duration::from_micros(t.tv_usec as u64)
    };
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// P law tracking r = 10 mm (1 - cos(pi t)) / 2; returns the wall time and per-period times.
fn closed_loop<R: Rig>(rig: &mut R, periods: u64) -> Result<(Duration, Vec<Duration>), BoxError>
where
    R::Error: 'static,
{
    rig.configure().map_err(|e| e.to_string())?;
    rig.activate().map_err(|e| e.to_string())?;
    let mut times = Vec::with_capacity(periods as usize);
    let start = Instant::now();
    let mut s = rig.read().map_err(|e| e.to_string())?;
    for _ in 0..periods {
        let t0 = Instant::now();
        let r = 0.005 * (1.0 - (std::f64::consts::PI * s.t).cos());
        rig.write(1000.0 * (r - s.position))
            .map_err(|e| e.to_string())?;
        s = rig.read().map_err(|e| e.to_string())?;
        times.push(t0.elapsed());
    }
    Ok((start.elapsed(), times))
}

#[derive(Debug)]
struct Stats {
    p50: f64,
    p99: f64,
    max: f64,
    mean: f64,
}

/// Width of the name column.
const NAME_WIDTH: usize = 44;

impl Stats {
    /// Microseconds.
    fn of(samples: &[Duration]) -> Stats {
        let mut us: Vec<f64> = samples.iter().map(|d| d.as_secs_f64() * 1e6).collect();
        us.sort_by(f64::total_cmp);
        let at = |q: f64| us[((us.len() - 1) as f64 * q).round() as usize];
        Stats {
            p50: at(0.5),
            p99: at(0.99),
            max: us[us.len() - 1],
            mean: us.iter().sum::<f64>() / us.len() as f64,
        }
    }

    fn header() {
        println!(
            "{:<NAME_WIDTH$} {:>10} {:>10} {:>10} {:>10}",
            "", "p50", "p99", "max", "mean"
        );
    }

    fn print(&self, name: &str) {
        println!(
            "{name:<NAME_WIDTH$} {:>7.1} us {:>7.1} us {:>7.1} us {:>7.1} us",
            self.p50, self.p99, self.max, self.mean
        );
    }
}

fn spawn_ready(cmd: &mut Process) -> Result<Child, BoxError> {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()?;
    if let Some(&cpu) = PEER_CPU.get()
        && let Err(e) = pin(child.id() as libc::pid_t, cpu)
    {
        let _ = child.kill();
        let _ = child.wait();
        return Err(e);
    }
    let stdout = child.stdout.take().ok_or("no stdout")?;
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line)?;
    if !line.contains("ready") {
        let _ = child.kill();
        return Err(format!("child did not get ready (said {line:?})").into());
    }
    Ok(child)
}

fn wait_exit(child: &mut Child) -> Result<(), BoxError> {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        if let Some(status) = child.try_wait()? {
            return if status.success() {
                Ok(())
            } else {
                Err(format!("child exited {status}").into())
            };
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            return Err("child did not exit".into());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A `recv` that does not block: `Ok(None)` when nothing is queued.
fn try_recv(sock: &UnixDatagram, buf: &mut [u8]) -> std::io::Result<Option<usize>> {
    // SAFETY: `buf` is valid and writable for `buf.len()` bytes; the descriptor is open.
    let n = unsafe {
        libc::recv(
            sock.as_raw_fd(),
            buf.as_mut_ptr().cast(),
            buf.len(),
            libc::MSG_DONTWAIT,
        )
    };
    if n >= 0 {
        return Ok(Some(n as usize));
    }
    let e = std::io::Error::last_os_error();
    match e.kind() {
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::Interrupted => Ok(None),
        _ => Err(e),
    }
}

/// The datagram counterpart of the hybrid wait, with the same back-off: polls with
/// non-blocking `recv`s for the window, then blocks in `recv`. (A datagram is its own
/// notification: nothing to drain.)
fn recv_hybrid(
    sock: &UnixDatagram,
    buf: &mut [u8],
    wait: &mut wait::HybridWait,
) -> std::io::Result<usize> {
    if let Some(r) = wait.spin(|| try_recv(sock, buf).transpose()) {
        return r;
    }
    sock.recv(buf)
}

fn encode_command(c: &CommandMsg) -> [u8; 24] {
    let mut b = [0u8; 24];
    b[..8].copy_from_slice(&c.seq.to_ne_bytes());
    b[8..16].copy_from_slice(&c.volts.to_ne_bytes());
    b[16..20].copy_from_slice(&c.kind.to_ne_bytes());
    b[20..24].copy_from_slice(&c.serial.to_ne_bytes());
    b
}

fn decode_command(b: &[u8]) -> Option<CommandMsg> {
    Some(CommandMsg {
        seq: u64::from_ne_bytes(b.get(..8)?.try_into().ok()?),
        volts: f64::from_ne_bytes(b.get(8..16)?.try_into().ok()?),
        kind: u32::from_ne_bytes(b.get(16..20)?.try_into().ok()?),
        serial: u32::from_ne_bytes(b.get(20..24)?.try_into().ok()?),
    })
}

fn encode_sample(s: &SampleMsg) -> [u8; 32] {
    let mut b = [0u8; 32];
    b[..8].copy_from_slice(&s.seq.to_ne_bytes());
    b[8..16].copy_from_slice(&s.t_ns.to_ne_bytes());
    b[16..24].copy_from_slice(&s.counts.to_ne_bytes());
    b[24..28].copy_from_slice(&s.flags.to_ne_bytes());
    b
}

fn decode_sample(b: &[u8]) -> Option<SampleMsg> {
    Some(SampleMsg {
        seq: u64::from_ne_bytes(b.get(..8)?.try_into().ok()?),
        t_ns: u64::from_ne_bytes(b.get(8..16)?.try_into().ok()?),
        counts: i64::from_ne_bytes(b.get(16..24)?.try_into().ok()?),
        flags: u32::from_ne_bytes(b.get(24..28)?.try_into().ok()?),
        run: 0,
    })
}

/// The answer to a command, as the simulator would give it (without a plant).
fn echo_of(c: &CommandMsg) -> SampleMsg {
    let seq = if c.kind == CommandKind::Reset as u32 {
        0
    } else {
        c.seq + 1
    };
    SampleMsg {
        seq,
        t_ns: seq * 1_000_000,
        counts: 0,
        flags: SAMPLE_VALID,
        run: 0,
    }
}

fn echo_uds(fd: i32, spin: Duration) -> Result<(), BoxError> {
    // SAFETY: the parent handed us this descriptor, open, and nothing else here owns it.
    let sock = unsafe { UnixDatagram::from_raw_fd(fd) };
    println!("ready");
    let mut buf = [0u8; 64];
    let mut wait = wait::HybridWait::new(spin);
    loop {
        let len = recv_hybrid(&sock, &mut buf, &mut wait)?;
        let c = decode_command(&buf[..len]).ok_or("short datagram")?;
        if c.kind == CommandKind::Shutdown as u32 {
            return Ok(());
        }
        sock.send(&encode_sample(&echo_of(&c)))?;
    }
}

/// Serves the lockstep protocol without a plant, waiting for commands as `eha-sim` does
/// (polling the entry for `spin`, then blocking on the command event), and answering each
/// with truth and sample, then a wake-up.
fn echo_iceoryx(instance: &str, spin: Duration) -> Result<(), BoxError> {
    let names = ServiceNames::new(instance).ok_or("bad instance")?;
    let node = protocol::node(protocol::SIM_NODE_NAME)?;
    let command = protocol::command_board_creator(
        node.service_builder(&names.command)
            .blackboard_creator::<u64>(),
    )
    .create()?;
    let sample = protocol::sample_qos(
        node.service_builder(&names.sample)
            .publish_subscribe::<SampleMsg>(),
    )
    .open_or_create_with_attributes(&protocol::mode_attribute(ShmMode::Lockstep))?;
    let truth = protocol::truth_qos(
        node.service_builder(&names.truth)
            .publish_subscribe::<TruthMsg>(),
    )
    .open_or_create()?;
    let command_wake =
        protocol::wake_qos(node.service_builder(&names.command_wake).event()).open_or_create()?;
    let sample_wake =
        protocol::wake_qos(node.service_builder(&names.sample_wake).event()).open_or_create()?;
    let reader = command.reader_builder().create()?;
    let entry = reader.entry::<CommandMsg>(&protocol::COMMAND_KEY)?;
    let mut last_serial = entry.get().serial;
    let listener = command_wake.listener_builder().create()?;
    let sample_pub = sample.publisher_builder().create()?;
    let truth_pub = truth.publisher_builder().create()?;
    let notifier = sample_wake.notifier_builder().create()?;
    let mut command_wait = wait::HybridWait::new(spin);
    println!("ready");
    loop {
        let c = *entry.get();
        if c.serial != last_serial {
            last_serial = c.serial;
            if c.kind == CommandKind::Shutdown as u32 {
                return Ok(());
            }
            let out = echo_of(&c);
            truth_pub.send_copy(TruthMsg {
                seq: out.seq,
                t_ns: out.t_ns,
                x: 0.0,
                v: 0.0,
                p1: 0.0,
                p2: 0.0,
                u_applied: c.volts,
            })?;
            sample_pub.send_copy(out)?;
            notifier.notify()?;
            continue;
        }
        let arrived = || (entry.get().serial != last_serial).then_some(());
        match command_wait.before_blocking(&listener, arrived) {
            Ok(Some(())) => continue,
            Ok(None) => {}
            Err(e) => return Err(format!("{e:?}").into()),
        }
        match listener.timed_wait(|_| {}, Duration::from_secs(5)) {
            Ok(0) => return Err("no command for 5 s".into()),
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
            Err(e) => return Err(format!("{e:?}").into()),
        }
    }
}
