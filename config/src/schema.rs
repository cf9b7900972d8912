//! The configuration schema. Field names are the TOML keys; units are SI, commands in volts.

use eha_control::EhaParams;
use eha_control::model::friction::FrictionDrift;
use eha_control::model::truth::TruthConfig;
use serde::{Deserialize, Serialize};

/// `[supervisor]` is the supervisor crate's own configuration type.
pub use eha_supervisor::{MAX_OVERRUN_BURST, SupervisorConfig};

/// A whole rig configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Schema version of the file; this build reads 1.
    pub schema: u32,
    /// `[plant]`: the physical parameters and the truth-model options.
    pub plant: PlantConfig,
    /// `[sensor]`: the position encoder as the simulator models it.
    pub sensor: SensorConfig,
    /// `[actuator]`: the pump command's range and DAC.
    pub actuator: ActuatorConfig,
    #[serde(rename = "loop")]
    /// `[loop]`: rate and scheduling of the control loop.
    pub control_loop: LoopConfig,
    /// `[controller]`: which controller runs, and every controller's gains.
    pub controller: ControllerConfig,
    /// `[estimator]`: the EKF the state-feedback controllers read.
    pub estimator: EstimatorConfig,
    /// `[reference]`: the reference of a run (`ehad run`; the service starts without one).
    pub reference: ReferenceConfig,
    /// `[backend]`: which rig the loop drives and how it connects.
    pub backend: BackendConfig,
    /// `[run]`: length and output directory of a single run.
    pub run: RunConfig,
    /// The service's operator control plane (`ehad serve`).
    #[serde(default)]
    pub control: ControlConfig,
    /// Recordings made by `ehactl record start` in service mode.
    #[serde(default)]
    pub recording: RecordingConfig,
    /// The safety supervisor's limits (every run, demo and service).
    #[serde(default)]
    pub supervisor: SupervisorConfig,
}

/// docs/plant.md §2.1 and the truth-model options of §3.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// Moving mass M [kg].
    pub mass: f64,
    /// Piston area Ap [m^2].
    pub piston_area: f64,
    /// Pump displacement Dp [m^3/rad].
    pub pump_displacement: f64,
    /// Effective bulk modulus beta_e [Pa].
    pub bulk_modulus: f64,
    /// Lumped cross-port leakage coefficient CT [m^3/(s Pa)].
    pub leakage: f64,
    /// Linear viscous friction eta of the Appendix C model [N s/m].
    pub viscous_friction: f64,
    /// Friction coefficient a1 of (D.4), `Ff = a2 v + sgn(v)(a1 v^2 + a3)` [N s^2/m^2]; an estimate fitted to Fig. D.1.
    pub a1: f64,
    /// Friction coefficient a2 of (D.4) [N s/m] (negative in the thesis).
    pub a2: f64,
    /// Coulomb friction a3 of (D.4) [N]; an estimate fitted to Fig. D.1.
    pub a3: f64,
    /// Sampling period of the printed Appendix D model [s], at which `printed_a32` and `printed_b3` hold.
    pub printed_ts: f64,
    /// Printed A(3,2) of the (D.10) model (-78.10); the chamber volume V0 is derived from it.
    pub printed_a32: f64,
    /// Printed B(3) of the (D.10) model (1.07 per volt); the pump gain Kv is derived from it.
    pub printed_b3: f64,
    /// Full stroke [m]; the piston moves +/- stroke/2 about mid-stroke.
    pub stroke: f64,
    /// Make-up accumulator pressure P_acc [Pa] (the check valves' supply in the truth model).
    pub accumulator_pressure: f64,
    /// Initial piston position of the truth plant [m] from mid-stroke; inside the stroke.
    pub x0: f64,
    /// RK4 sub-steps of the truth plant per control period (1 to 1000).
    pub substeps: u32,
    /// Pump-motor time constant [s]; 0 disables the lag.
    pub motor_lag: f64,
    /// Slow drift of the friction coefficients in the truth plant.
    pub drift: DriftConfig,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// Friction drift of the truth plant, `a_i(t) = a_i (1 + amplitude sin(2 pi f_i t + phi_i))`
/// for the (D.4) coefficients a1, a2, a3 (the +/-10 % uncertainty of D.2.2 at amplitude 0.1).
pub struct DriftConfig {
    /// Relative amplitude, in [0, 1); 0 is the nominal plant.
    pub amplitude: f64,
    /// f_i of a1, a2, a3 [Hz].
    pub freq_hz: [f64; 3],
    /// phi_i of a1, a2, a3 [rad].
    pub phase: [f64; 3],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// The position encoder the simulator models (a Gurley LE18-style linear encoder on a
/// quadrature counter).
pub struct SensorConfig {
    /// Encoder resolution [m per count].
    pub resolution: f64,
    /// Transport delay in whole periods.
    pub delay_samples: u32,
    /// Seed of the noise generator: equal seeds give equal runs.
    pub seed: u64,
    /// Additive measurement noise, on top of the quantisation.
    pub noise: NoiseConfig,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// The distribution of additive sensor noise.
pub enum NoiseKind {
    /// No noise: the reading is the quantised position.
    None,
    /// Uniform in +/- `amplitude`.
    Uniform,
    /// Gaussian with standard deviation `amplitude`.
    Gaussian,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// Additive sensor noise.
pub struct NoiseConfig {
    /// Its distribution.
    pub kind: NoiseKind,
    /// Half-width (uniform) or standard deviation (gaussian) [m].
    pub amplitude: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// The pump command.
pub struct ActuatorConfig {
    /// Command saturation [V]: commands are clamped to +/- max_volts.
    pub max_volts: f64,
    /// DAC resolution over +/- max_volts [bits] (the simulator quantises the command to it).
    pub dac_bits: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// What the loop does after a period that ran past its deadline.
pub enum OverrunPolicy {
    /// Resume at the next period boundary after an overrun; missed periods are counted.
    Skip,
    /// Run the missed periods back to back.
    CatchUp,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// The control loop's rate and real-time scheduling.
pub struct LoopConfig {
    /// Control rate [Hz]; the period is Ts = 1 / rate_hz.
    pub rate_hz: f64,
    /// SCHED_FIFO priority of the loop thread, when the process may set it.
    pub priority: i32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    /// CPU the loop thread is pinned to, when permitted; None: no pinning.
    pub cpu: Option<usize>,
    /// See [`OverrunPolicy`].
    pub overrun_policy: OverrunPolicy,
}

/// Which controller runs, and the gains of every controller (so a switch needs no new file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// The controller that runs at start.
    pub kind: ControllerKind,
    /// Gains of the H-inf PI plus feedforward law (C.10).
    pub hinf_pi_ff: HinfPiFfConfig,
    /// Gains of the PID.
    pub pid: PidConfig,
    /// The H2 controller has no hand-written default: its matrices come from `eha-synth
    /// --method h2` (a gains file, or pasted here).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub h2: Option<H2Config>,
    /// The thesis's robust sliding-mode law (D.16)/(D.26).
    pub rsmc: SmcConfig,
    /// The Wang 2008-style sliding-mode baseline (LQR surface, nominal friction only).
    pub wang_smc: SmcConfig,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// The run-time controllers, by their config and CLI names.
pub enum ControllerKind {
    /// H-inf PI plus feedforward (C.10); Ziegler-Nichols PI gains run on it too.
    HinfPiFf,
    /// PID with a filtered derivative.
    Pid,
    /// H2 model-reference dynamic output feedback (B.3).
    H2,
    /// Robust discrete-time sliding mode (D.16)/(D.26).
    Rsmc,
    /// Wang 2008-style sliding mode: LQR surface, nominal model, no uncertainty bounds.
    WangSmc,
}

impl ControllerKind {
    /// Every kind, in the order tables list them.
    pub const ALL: [ControllerKind; 5] = [
        ControllerKind::HinfPiFf,
        ControllerKind::Pid,
        ControllerKind::H2,
        ControllerKind::Rsmc,
        ControllerKind::WangSmc,
    ];

    /// The name in config files and on the command line (`hinf_pi_ff`, ...).
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::HinfPiFf => "hinf_pi_ff",
            ControllerKind::Pid => "pid",
            ControllerKind::H2 => "h2",
            ControllerKind::Rsmc => "rsmc",
            ControllerKind::WangSmc => "wang_smc",
        }
    }

    /// Parses a controller name as given on a command line.
    pub fn from_name(name: &str) -> Result<Self, crate::ConfigError> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or_else(|| crate::ConfigError::Invalid {
                origin: "command line".into(),
                field: "controller".into(),
                value: format!("{name:?}"),
                expected: format!("one of {}", Self::ALL.map(|k| k.name()).join(", ")),
            })
    }
}

/// (C.10) gains: u = Kp e_k + Ki sum e_i + Kff G (r_{k-1} - r_k).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HinfPiFfConfig {
    /// Proportional gain Kp [V/m].
    pub kp: f64,
    /// Integral gain Ki [V/m] on the running sum of the errors `sum e_i` (not scaled by Ts).
    pub ki: f64,
    /// Feedforward gain Kff [V/m] on the reference change `G (r_{k-1} - r_k)`.
    pub kff: f64,
    /// The feedforward filter G (a static gain; 1 in the thesis).
    pub g: f64,
    /// Conditional integration at the saturation; the printed law has none (`false`).
    pub anti_windup: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// PID gains: `u = kp e + ki integral(e) + kd de/dt`, the derivative through a first-order
/// filter.
pub struct PidConfig {
    /// Proportional gain [V/m].
    pub kp: f64,
    /// Integral gain [V/(m s)].
    pub ki: f64,
    /// Derivative gain [V s/m].
    pub kd: f64,
    /// Corner frequency of the derivative's first-order filter [Hz].
    pub derivative_filter_hz: f64,
}

/// A discrete state-space block `x+ = a x + b u`, `y = c x + d u`; matrices as lists of rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateSpaceConfig {
    /// State matrix, n x n.
    pub a: Vec<Vec<f64>>,
    /// Input matrix, n x 1.
    pub b: Vec<Vec<f64>>,
    /// Output matrix, 1 x n.
    pub c: Vec<Vec<f64>>,
    /// Feedthrough, 1 x 1.
    pub d: Vec<Vec<f64>>,
}

/// The H2 model-reference controller of Appendix B at run time: the reference model turns the
/// reference r into the model output yr (B.2), and the controller (B.3) acts on the tracking
/// error e2 = yr - y.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct H2Config {
    /// Discrete reference model, input r (m), output yr (m); `d` must be zero (yr is computed
    /// from the model state before r of the same period is known).
    pub reference_model: StateSpaceConfig,
    /// (B.3): input e2 (m), output u (V). (Not named `controller`: that key tags the
    /// controller kind in gains files.)
    pub feedback: StateSpaceConfig,
}

/// Which discretisation of the Appendix D model a sliding-mode law uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SmcModel {
    /// Exact zero-order hold (docs/plant.md §4.4).
    Zoh,
    /// The printed forward-Euler model (D.5)-(D.8).
    Euler,
}

/// How the reaching law bounds the friction uncertainty (the alpha/beta terms of (D.26)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SmcUncertainty {
    /// (D.27)-(D.29) evaluated every period at the current state (the thesis's RSMC).
    PerStep,
    /// Constant bounds over the rig's operating envelope.
    Envelope,
    /// None: nominal friction compensation only (Wang 2008, which did not model it).
    None,
}

/// A discrete sliding-mode law (D.16)/(D.26): surface `S = C z1e + z2e` in the regular form
/// `z = J x` of the design model, Gao's reaching law with `q` and `epsilon`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SmcConfig {
    /// `C` of (D.16).
    pub surface: [f64; 2],
    /// The design model of the regular form and the law.
    pub model: SmcModel,
    /// `q` [1/s], with `0 < q Ts < 1`.
    pub q: f64,
    /// `eps` [units of S per second], > 0.
    pub epsilon: f64,
    /// Use the desired state at k+1 (docs/thesis-inconsistencies.md §11); `false` is (D.26) as
    /// printed.
    pub feedforward: bool,
    /// How the friction uncertainty is bounded in the reaching law.
    pub uncertainty: SmcUncertainty,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// The EKF on the (D.5)-(D.7) model, position measured.
pub struct EstimatorConfig {
    /// Process noise variances of (x, v, a) per period.
    pub q: [f64; 3],
    /// Measurement variance [m^2]; `None`: resolution^2 / 12 plus the configured noise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub r: Option<f64>,
}

/// The reference signal (docs/plant.md §6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReferenceConfig {
    /// (D.4) scaled: 0.2 gives the 0.02 m version.
    D4 {
        /// Factor on the printed (D.4) trajectory, whose final level is 0.1 m.
        scale: f64,
    },
    /// Steps `[time, level]` with quintic ramps of `ramp` seconds.
    QuasiStep {
        /// `[time [s], level [m]]` pairs, in time order.
        steps: Vec<[f64; 2]>,
        /// Duration of each quintic ramp [s].
        ramp: f64,
    },
    /// r = A (1 - cos 2 pi f t).
    Sine {
        /// A [m]: r swings between 0 and 2 A.
        amplitude: f64,
        /// f [Hz].
        freq_hz: f64,
    },
    /// A CSV trajectory with columns t,r (and optional dr, d2r).
    Csv {
        /// Path of the CSV file.
        path: String,
    },
    /// Stepped sines r = A (1 - cos w t) for frequency response (Fig. 4.7): each frequency
    /// [rad/s] runs `settle_cycles` periods (and at least `settle_s` seconds, rounded up to whole
    /// periods), then `cycles` periods to be measured.
    SteppedSine {
        /// A [m].
        amplitude: f64,
        /// The frequencies w, in the order run [rad/s].
        freqs_rad_s: Vec<f64>,
        /// Measured periods per frequency.
        cycles: u32,
        /// Settling periods per frequency (at least).
        settle_cycles: u32,
        /// Least settling time per frequency [s]; 0 when omitted.
        #[serde(default)]
        settle_s: f64,
    },
    /// A linear chirp r = A (1 - cos phi(t)): the frequency sweeps from `f0_hz` to `f1_hz` in
    /// `duration` seconds, then runs on at `f1_hz` to the next whole turn and rests at 0.
    Chirp {
        /// A [m].
        amplitude: f64,
        /// Start frequency [Hz].
        f0_hz: f64,
        /// End frequency [Hz].
        f1_hz: f64,
        /// Sweep time [s].
        duration: f64,
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// The rig the loop drives.
pub struct BackendConfig {
    /// Which backend.
    pub kind: BackendKind,
    /// The simulator backend's settings (`kind = "sim"`).
    pub sim: SimBackendConfig,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// The backends this build knows.
pub enum BackendKind {
    /// The simulated rig `eha-sim`, over iceoryx2 shared memory (`[backend.sim]`).
    Sim,
    /// A PCI-DAS1602/16 card with a Gurley LE18 encoder (cargo feature `das1602`).
    Das1602,
    /// A CANopen I/O node over SocketCAN (cargo feature `canopen`).
    Canopen,
}

impl BackendKind {
    /// The name in the configuration file, which is also the backend's cargo feature.
    pub fn name(self) -> &'static str {
        match self {
            BackendKind::Sim => "sim",
            BackendKind::Das1602 => "das1602",
            BackendKind::Canopen => "canopen",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
/// How the simulator keeps time.
pub enum SimMode {
    /// One plant period per command: deterministic, faster than real time.
    Lockstep,
    /// The simulator free-runs on its own clock, holding the last command.
    Realtime,
}

impl SimMode {
    /// The name in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            SimMode::Lockstep => "lockstep",
            SimMode::Realtime => "realtime",
        }
    }
}

/// What `ehad serve` does once the simulator is found dead (after the backend-error trip).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PeerLossPolicy {
    /// Stop in order (safe state, recordings finished) and exit non-zero, so that systemd's
    /// `Restart=on-failure` starts daemon and simulator afresh. The default: nothing is
    /// left half-connected.
    #[default]
    Exit,
    /// Stay up in fault (reset refused while the simulator is gone), for inspection.
    Fault,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// The simulator backend: `eha-sim` over iceoryx2 shared memory.
pub struct SimBackendConfig {
    /// Names the shared-memory services (1 to 64 of A-Z a-z 0-9 _ -); one rig per instance.
    pub instance: String,
    /// Lockstep or real time.
    pub mode: SimMode,
    /// Whether ehad starts eha-sim itself.
    pub spawn: bool,
    /// How long connecting waits for the simulator [ms].
    pub connect_timeout_ms: u64,
    /// How long a read waits for a sample before it fails [ms].
    pub sample_timeout_ms: u64,
    /// After this long without a sign of life the peer counts as dead [ms].
    pub peer_timeout_ms: u64,
    /// How long a lockstep wait polls shared memory before it blocks on the wake-up event [us];
    /// 0 blocks at once (no CPU spent, slower round trips).
    pub spin_us: u64,
    /// `exit` (default) or `fault`: see [`PeerLossPolicy`].
    #[serde(default)]
    pub on_peer_loss: PeerLossPolicy,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// A single run (`ehad run`).
pub struct RunConfig {
    /// Length of a run [s].
    pub duration: f64,
    /// Where the CSV, plot and summary go.
    pub out_dir: String,
}

/// The Unix-socket control plane. Requests that move the rig are accepted only from members
/// of `operator_group` (and root); `status`, `stats` and `watch` also from `viewer_group`.
/// Keys left out take the defaults below.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlConfig {
    /// Socket path (the systemd unit's RuntimeDirectory makes /run/eha).
    pub socket: String,
    /// Group name, or a numeric gid as text.
    pub operator_group: String,
    /// Group allowed to read status, stats and watch (name or numeric gid).
    pub viewer_group: String,
    /// Longest request line accepted [bytes].
    pub max_request_bytes: usize,
    /// Absolute directories `reference set csv` may read from (files beneath them, symlinks
    /// only if they stay beneath them).
    pub reference_dirs: Vec<String>,
    /// Absolute directories `controller set --gains` may read from (the same rules).
    pub gains_dirs: Vec<String>,
    /// Largest reference or gains file read for a request [bytes].
    pub max_file_bytes: u64,
    /// A request gives up on reading its file after this long [ms].
    pub file_timeout_ms: u64,
    /// A connection without a request for this long is closed [s] (a `watch` is not idle).
    pub idle_timeout_s: u64,
    /// The user the daemon runs as (besides root): `ehactl` trusts a server running as root,
    /// as this user or as the invoking user, and no other.
    pub service_user: String,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            socket: "/run/eha/ehad.sock".into(),
            operator_group: "eha-operator".into(),
            viewer_group: "eha-viewer".into(),
            max_request_bytes: 4096,
            reference_dirs: vec!["/var/lib/eha/references".into()],
            gains_dirs: vec!["/etc/eha/gains".into(), "/var/lib/eha/gains".into()],
            max_file_bytes: 16 << 20,
            file_timeout_ms: 2000,
            idle_timeout_s: 300,
            service_user: "eha".into(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
/// Recordings of the service.
pub struct RecordingConfig {
    /// Directory for recordings without an explicit path.
    pub dir: String,
    /// Also write an MCAP file next to the CSV (PlotJuggler, Foxglove).
    pub mcap: bool,
    /// Records the loop-to-writer ring holds (at 1 kHz, 8192 is 8 s of slack for the writer).
    pub ring_capacity: usize,
}

impl Default for RecordingConfig {
    fn default() -> Self {
        Self {
            dir: "/var/lib/eha/recordings".into(),
            mcap: true,
            ring_capacity: 8192,
        }
    }
}

impl Config {
    /// Control period Ts [s].
    pub fn period(&self) -> f64 {
        1.0 / self.control_loop.rate_hz
    }

    /// The supervisor's limits: `[supervisor]` with what follows from the loop rate, the
    /// pump's top speed and the actuator's saturation.
    pub fn supervisor_limits(&self) -> eha_supervisor::Limits {
        eha_supervisor::Limits::new(
            self.supervisor,
            self.period(),
            self.eha_params().max_speed(),
            self.actuator.max_volts,
        )
    }

    /// The plant parameters as the maths crate takes them.
    pub fn eha_params(&self) -> EhaParams {
        let p = &self.plant;
        EhaParams {
            mass: p.mass,
            piston_area: p.piston_area,
            pump_displacement: p.pump_displacement,
            bulk_modulus: p.bulk_modulus,
            leakage: p.leakage,
            viscous_friction: p.viscous_friction,
            a1: p.a1,
            a2: p.a2,
            a3: p.a3,
            printed_ts: p.printed_ts,
            printed_a32: p.printed_a32,
            printed_b3: p.printed_b3,
            stroke: p.stroke,
            accumulator_pressure: p.accumulator_pressure,
            max_volts: self.actuator.max_volts,
        }
    }

    /// The simulated rig's truth model (docs/plant.md §3).
    pub fn truth_config(&self) -> TruthConfig {
        let p = &self.plant;
        TruthConfig {
            params: self.eha_params(),
            x0: p.x0,
            drift: FrictionDrift {
                amplitude: p.drift.amplitude,
                freq_hz: p.drift.freq_hz,
                phase: p.drift.phase,
            },
            substeps: p.substeps,
            motor_lag: (p.motor_lag > 0.0).then_some(p.motor_lag),
        }
    }

    /// Measurement variance for the estimator: configured, or quantisation plus noise.
    pub fn measurement_variance(&self) -> f64 {
        if let Some(r) = self.estimator.r {
            return r;
        }
        let q = self.sensor.resolution;
        let a = self.sensor.noise.amplitude;
        let noise = match self.sensor.noise.kind {
            NoiseKind::None => 0.0,
            NoiseKind::Uniform => a * a / 3.0,
            NoiseKind::Gaussian => a * a,
        };
        q * q / 12.0 + noise
    }
}
