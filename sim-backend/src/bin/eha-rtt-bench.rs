//! `eha-rtt-bench`: command -> sample round trips between two processes, over iceoryx2 (the
//! `ShmRig` client against an echo server speaking the lockstep protocol, blocking on events)
//! and over a Unix datagram socket pair (the same 32-byte exchange), side by side in one run;
//! then the lockstep closed loop through `ShmRig` and a real `eha-sim`, and the same loop
//! in process for reference. Timing belongs here, never in tests.

use std::io::{BufRead, BufReader};
use std::os::fd::{AsRawFd, FromRawFd};
use std::os::unix::net::UnixDatagram;
use std::process::{Child, Command as Process, ExitCode, Stdio};
use std::time::{Duration, Instant};

use clap::Parser;
use eha_hal::msg::{Command, CommandKind, SAMPLE_VALID, SampleMsg, TruthMsg};
use eha_hal::shm::protocol::{self, ServiceNames};
use eha_hal::shm::{ShmConfig, ShmMode, ShmRig};
use eha_hal::{Lifecycle, PositionSensor, PumpActuator, Rig};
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
    /// Internal: run as the iceoryx2 echo server of this instance.
    #[arg(long, hide = true)]
    echo_iox: Option<String>,
    /// Internal: run as the Unix datagram echo server on this inherited descriptor.
    #[arg(long, hide = true)]
    echo_uds_fd: Option<i32>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = if let Some(instance) = &cli.echo_iox {
        echo_iceoryx(instance)
    } else if let Some(fd) = cli.echo_uds_fd {
        echo_uds(fd)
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

/// Round trips per turn of each transport.
const BLOCK: usize = 500;

fn bench(cli: &Cli) -> Result<(), BoxError> {
    let n = cli.round_trips.max(1);
    let total = n + cli.warmup;
    let exe = std::env::current_exe()?;
    println!(
        "round trip command -> sample between two processes, {n} round trips after {} warm-up",
        cli.warmup
    );

    // Both echo servers run at once and the two transports take turns in blocks, so both
    // see the same machine load.
    let instance = format!("rttbench_{}", std::process::id());
    let mut iox_echo = spawn_ready(Process::new(&exe).arg("--echo-iox").arg(&instance))?;
    let mut rig = connect(&instance)?;
    rig.configure()?;
    rig.activate()?;

    let (mine, theirs) = UnixDatagram::pair()?;
    let fd = theirs.as_raw_fd();
    // SAFETY: clears close-on-exec on a descriptor we own, so the child inherits it.
    if unsafe { libc::fcntl(fd, libc::F_SETFD, 0) } != 0 {
        return Err(std::io::Error::last_os_error().into());
    }
    let mut uds_echo = spawn_ready(Process::new(&exe).arg("--echo-uds-fd").arg(fd.to_string()))?;
    drop(theirs);

    let mut iox = Vec::with_capacity(total);
    let mut uds = Vec::with_capacity(total);
    let mut buf = [0u8; 64];
    let mut k = 0u64;
    while iox.len() < total {
        let block = BLOCK.min(total - iox.len());
        for _ in 0..block {
            let t0 = Instant::now();
            rig.write(1.0)?;
            let s = rig.read()?;
            iox.push(t0.elapsed());
            std::hint::black_box(s);
        }
        for _ in 0..block {
            let cmd = Command {
                seq: k,
                volts: 1.0,
                kind: 0,
                serial: 0,
            };
            let t0 = Instant::now();
            mine.send(&encode_command(&cmd))?;
            let len = mine.recv(&mut buf)?;
            uds.push(t0.elapsed());
            let s = decode_sample(&buf[..len]).ok_or("short datagram")?;
            if s.seq != k + 1 {
                return Err(format!("uds echo: expected seq {}, got {}", k + 1, s.seq).into());
            }
            k += 1;
        }
    }
    rig.shutdown()?;
    drop(rig);
    wait_exit(&mut iox_echo)?;
    let shutdown = Command {
        seq: 0,
        volts: 0.0,
        kind: CommandKind::Shutdown as u32,
        serial: 0,
    };
    mine.send(&encode_command(&shutdown))?;
    wait_exit(&mut uds_echo)?;

    let iox = Stats::of(&iox[cli.warmup..]);
    let uds = Stats::of(&uds[cli.warmup..]);
    println!(
        "{:<28} {:>10} {:>10} {:>10} {:>10}",
        "", "p50", "p99", "max", "mean"
    );
    iox.print("iceoryx2 (ShmRig, events)");
    uds.print("unix datagram socket pair");
    println!(
        "ratio iceoryx2 / unix datagram: p50 {:.2}, p99 {:.2}, max {:.2}",
        iox.p50 / uds.p50,
        iox.p99 / uds.p99,
        iox.max / uds.max
    );

    // Closed loop through a real eha-sim.
    let periods = (cli.sim_seconds / 1e-3).round() as u64;
    let sim_exe = exe.with_file_name("eha-sim");
    let instance = format!("rttbench_sim_{}", std::process::id());
    let mut sim =
        spawn_ready(Process::new(&sim_exe).args(["--instance", &instance, "--mode", "lockstep"]))?;
    let mut rig = connect(&instance)?;
    let (wall, rtts) = closed_loop(&mut rig, periods)?;
    rig.shutdown()?;
    drop(rig);
    wait_exit(&mut sim)?;
    let loop_stats = Stats::of(&rtts);
    println!();
    println!(
        "lockstep closed loop, P law, {periods} periods of 1 ms ({:.1} simulated s)",
        cli.sim_seconds
    );
    loop_stats.print("ShmRig <-> eha-sim, per period");
    println!(
        "  throughput through both processes: {:.1} simulated s per wall s ({:.0} periods/s)",
        cli.sim_seconds / wall.as_secs_f64(),
        periods as f64 / wall.as_secs_f64()
    );
    let mut local = InProcessRig::new(SimRigConfig::default())?;
    let (wall, _) = closed_loop(&mut local, periods)?;
    println!(
        "  same loop in process (InProcessRig): {:.1} simulated s per wall s",
        cli.sim_seconds / wall.as_secs_f64()
    );
    Ok(())
}

fn connect(instance: &str) -> Result<ShmRig, BoxError> {
    Ok(ShmRig::connect(ShmConfig {
        instance: instance.to_string(),
        mode: ShmMode::Lockstep,
        resolution_m: 1e-7,
        connect_timeout: Duration::from_secs(10),
        sample_timeout: Duration::from_secs(2),
        max_volts: 10.0,
    })?)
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

    fn print(&self, name: &str) {
        println!(
            "{name:<28} {:>7.1} us {:>7.1} us {:>7.1} us {:>7.1} us",
            self.p50, self.p99, self.max, self.mean
        );
    }
}

fn spawn_ready(cmd: &mut Process) -> Result<Child, BoxError> {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()?;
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

fn encode_command(c: &Command) -> [u8; 24] {
    let mut b = [0u8; 24];
    b[..8].copy_from_slice(&c.seq.to_ne_bytes());
    b[8..16].copy_from_slice(&c.volts.to_ne_bytes());
    b[16..20].copy_from_slice(&c.kind.to_ne_bytes());
    b[20..24].copy_from_slice(&c.serial.to_ne_bytes());
    b
}

fn decode_command(b: &[u8]) -> Option<Command> {
    Some(Command {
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
        _reserved: 0,
    })
}

/// The answer to a command, as the simulator would give it (without a plant).
fn echo_of(c: &Command) -> SampleMsg {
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
        _reserved: 0,
    }
}

fn echo_uds(fd: i32) -> Result<(), BoxError> {
    // SAFETY: the parent handed us this descriptor, open, and nothing else here owns it.
    let sock = unsafe { UnixDatagram::from_raw_fd(fd) };
    println!("ready");
    let mut buf = [0u8; 64];
    loop {
        let len = sock.recv(&mut buf)?;
        let c = decode_command(&buf[..len]).ok_or("short datagram")?;
        if c.kind == CommandKind::Shutdown as u32 {
            return Ok(());
        }
        sock.send(&encode_sample(&echo_of(&c)))?;
    }
}

/// Serves the lockstep protocol without a plant: blocks on the command event, answers each
/// command with truth and sample, then a wake-up, as `eha-sim` does.
fn echo_iceoryx(instance: &str) -> Result<(), BoxError> {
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
    let entry = reader.entry::<Command>(&protocol::COMMAND_KEY)?;
    let mut last_serial = entry.get().serial;
    let listener = command_wake.listener_builder().create()?;
    let sample_pub = sample.publisher_builder().create()?;
    let truth_pub = truth.publisher_builder().create()?;
    let notifier = sample_wake.notifier_builder().create()?;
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
        match listener.timed_wait(|_| {}, Duration::from_secs(5)) {
            Ok(0) => return Err("no command for 5 s".into()),
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
            Err(e) => return Err(format!("{e:?}").into()),
        }
    }
}
