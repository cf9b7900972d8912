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
    pub plant: PlantConfig,
    pub sensor: SensorConfig,
    pub actuator: ActuatorConfig,
    #[serde(rename = "loop")]
    pub control_loop: LoopConfig,
    pub controller: ControllerConfig,
    pub estimator: EstimatorConfig,
    pub reference: ReferenceConfig,
    pub backend: BackendConfig,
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

/// PLANT.md 1.1 and the truth-model options of 1.2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    pub mass: f64,
    pub piston_area: f64,
    pub pump_displacement: f64,
    pub bulk_modulus: f64,
    pub leakage: f64,
    pub viscous_friction: f64,
    pub a1: f64,
    pub a2: f64,
    pub a3: f64,
    pub printed_ts: f64,
    pub printed_a32: f64,
    pub printed_b3: f64,
    pub stroke: f64,
    pub accumulator_pressure: f64,
    pub x0: f64,
    pub substeps: u32,
    /// Pump-motor time constant [s]; 0 disables the lag.
    pub motor_lag: f64,
    pub drift: DriftConfig,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriftConfig {
    pub amplitude: f64,
    pub freq_hz: [f64; 3],
    pub phase: [f64; 3],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorConfig {
    /// Encoder resolution [m per count].
    pub resolution: f64,
    /// Transport delay in whole periods.
    pub delay_samples: u32,
    pub seed: u64,
    pub noise: NoiseConfig,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseKind {
    None,
    Uniform,
    Gaussian,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    pub kind: NoiseKind,
    /// Half-width (uniform) or standard deviation (gaussian) [m].
    pub amplitude: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorConfig {
    pub max_volts: f64,
    pub dac_bits: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OverrunPolicy {
    /// Resume at the next period boundary after an overrun; missed periods are counted.
    Skip,
    /// Run the missed periods back to back.
    CatchUp,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopConfig {
    pub rate_hz: f64,
    pub priority: i32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu: Option<usize>,
    pub overrun_policy: OverrunPolicy,
}

/// Which controller runs, and the gains of every controller (so a switch needs no new file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    pub kind: ControllerKind,
    pub hinf_pi_ff: HinfPiFfConfig,
    pub pid: PidConfig,
    /// The H2 controller has no hand-written default: its matrices come from `eha-synth
    /// --method h2` (a gains file, or pasted here).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub h2: Option<H2Config>,
    pub rsmc: SmcConfig,
    pub wang_smc: SmcConfig,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// H-inf PI plus feedforward (C.10); Ziegler-Nichols PI gains run on it too.
    HinfPiFf,
    Pid,
    /// H2 model-reference dynamic output feedback (B.3).
    H2,
    /// Robust discrete-time sliding mode (D.16)/(D.26).
    Rsmc,
    /// Wang 2008-style sliding mode: LQR surface, nominal model, no uncertainty bounds.
    WangSmc,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 5] = [
        ControllerKind::HinfPiFf,
        ControllerKind::Pid,
        ControllerKind::H2,
        ControllerKind::Rsmc,
        ControllerKind::WangSmc,
    ];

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
    pub kp: f64,
    pub ki: f64,
    pub kff: f64,
    pub g: f64,
    pub anti_windup: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidConfig {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    pub derivative_filter_hz: f64,
}

/// A discrete state-space block `x+ = a x + b u`, `y = c x + d u`; matrices as lists of rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateSpaceConfig {
    pub a: Vec<Vec<f64>>,
    pub b: Vec<Vec<f64>>,
    pub c: Vec<Vec<f64>>,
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
    /// Exact zero-order hold (PLANT.md 1.3).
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
    pub model: SmcModel,
    /// `q` [1/s], with `0 < q Ts < 1`.
    pub q: f64,
    /// `eps` [units of S per second], > 0.
    pub epsilon: f64,
    /// Use the desired state at k+1 (PLANT.md 1.3); `false` is (D.26) as printed.
    pub feedforward: bool,
    pub uncertainty: SmcUncertainty,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Process noise variances of (x, v, a) per period.
    pub q: [f64; 3],
    /// Measurement variance [m^2]; `None`: resolution^2 / 12 plus the configured noise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub r: Option<f64>,
}

/// The reference signal (PLANT.md section 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ReferenceConfig {
    /// (D.4) scaled: 0.2 gives the 0.02 m version.
    D4 { scale: f64 },
    /// Steps `[time, level]` with quintic ramps of `ramp` seconds.
    QuasiStep { steps: Vec<[f64; 2]>, ramp: f64 },
    /// r = A (1 - cos 2 pi f t).
    Sine { amplitude: f64, freq_hz: f64 },
    /// A CSV trajectory with columns t,r (and optional dr, d2r).
    Csv { path: String },
    /// Stepped sines r = A (1 - cos w t) for frequency response (Fig. 4.7): each frequency
    /// [rad/s] runs `settle_cycles` periods (and at least `settle_s` seconds, rounded up to whole
    /// periods), then `cycles` periods to be measured.
    SteppedSine {
        amplitude: f64,
        freqs_rad_s: Vec<f64>,
        cycles: u32,
        settle_cycles: u32,
        #[serde(default)]
        settle_s: f64,
    },
    /// A linear chirp r = A (1 - cos phi(t)): the frequency sweeps from `f0_hz` to `f1_hz` in
    /// `duration` seconds, then runs on at `f1_hz` to the next whole turn and rests at 0.
    Chirp {
        amplitude: f64,
        f0_hz: f64,
        f1_hz: f64,
        duration: f64,
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BackendConfig {
    pub kind: BackendKind,
    pub sim: SimBackendConfig,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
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
pub enum SimMode {
    /// One plant period per command: deterministic, faster than real time.
    Lockstep,
    /// The simulator free-runs on its own clock, holding the last command.
    Realtime,
}

impl SimMode {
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
pub struct SimBackendConfig {
    pub instance: String,
    pub mode: SimMode,
    /// Whether ehad starts eha-sim itself.
    pub spawn: bool,
    pub connect_timeout_ms: u64,
    pub sample_timeout_ms: u64,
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

    /// The simulated rig's truth model (PLANT.md 1.2).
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
