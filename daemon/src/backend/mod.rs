//! The backend registry: `[backend] kind` names the rig, each backend is one module behind
//! its cargo feature, and connecting is one `match` that returns one enum, [`Backend`], which
//! the loop drives by static dispatch (a `match` per HAL call, no trait objects). Adding a
//! backend: docs/hal.md ("How to add a backend").

pub mod sim;

use std::path::Path;

use eha_config::{BackendKind, Config};
use eha_hal::pacing::RigPacing;
use eha_hal::shm::{ShmError, ShmRig};
use eha_hal::{
    Actuator, ErrorKind, ErrorType, Lifecycle, LifecycleState, PositionSensor, Rig, Sample,
    TruthState, TruthTap, Unsupported,
};

use crate::run::RunError;
use crate::sim_process::SimProcess;

/// The rig the configuration names.
#[derive(Debug)]
pub enum Backend {
    /// `kind = "sim"`: `eha-sim` over iceoryx2 shared memory.
    Sim(ShmRig),
}

/// An error of whichever backend runs.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    /// From the simulator client.
    #[error(transparent)]
    Sim(#[from] ShmError),
}

impl eha_hal::Error for BackendError {
    fn kind(&self) -> ErrorKind {
        match self {
            BackendError::Sim(e) => e.kind(),
        }
    }
}

/// A connected backend, and the simulator process when `ehad` started one.
#[derive(Debug)]
pub struct Connected {
    /// The rig, configured and active (I/O open, 0 V).
    pub rig: Backend,
    /// The `eha-sim` this process spawned, if any.
    pub sim: Option<SimProcess>,
}

/// Connects to the backend `[backend] kind` names, then configures and activates it.
pub fn connect(
    config: &Config,
    config_path: &Path,
    sim_bin: Option<&Path>,
) -> Result<Connected, RunError> {
    match config.backend.kind {
        BackendKind::Sim => {
            let (sim, rig) = sim::connect(config, config_path, sim_bin)?;
            Ok(Connected {
                rig: Backend::Sim(rig),
                sim,
            })
        }
        kind @ (BackendKind::Das1602 | BackendKind::Canopen) => Err(unavailable(kind)),
    }
}

/// A backend this build cannot drive: built without its feature, or a slot whose driver is
/// not written yet.
fn unavailable(kind: BackendKind) -> RunError {
    let feature = kind.name();
    let built = match kind {
        BackendKind::Das1602 => cfg!(feature = "das1602"),
        BackendKind::Canopen => cfg!(feature = "canopen"),
        BackendKind::Sim => true,
    };
    RunError::Backend(if built {
        format!(
            "`backend.kind` = \"{feature}\": this backend's driver is not part of this release \
             yet; accepted: \"sim\""
        )
    } else {
        format!(
            "`backend.kind` = \"{feature}\": this ehad was built without that backend; \
             rebuild with `cargo build --release -p eha-daemon --features {feature}`, or use \
             \"sim\""
        )
    })
}

/// Dispatches a call to the backend inside.
macro_rules! each {
    ($self:expr, $r:ident => $e:expr) => {
        match $self {
            Backend::Sim($r) => $e.map_err(BackendError::Sim),
        }
    };
}

impl ErrorType for Backend {
    type Error = BackendError;
}

impl PositionSensor for Backend {
    #[inline]
    fn read(&mut self) -> Result<Sample, BackendError> {
        each!(self, r => r.read())
    }
}

impl Actuator for Backend {
    #[inline]
    fn write(&mut self, volts: f64) -> Result<(), BackendError> {
        each!(self, r => r.write(volts))
    }
    #[inline]
    fn write_safe(&mut self) -> Result<(), BackendError> {
        each!(self, r => r.write_safe())
    }
}

impl Lifecycle for Backend {
    fn state(&self) -> LifecycleState {
        match self {
            Backend::Sim(r) => r.state(),
        }
    }
    fn configure(&mut self) -> Result<(), BackendError> {
        each!(self, r => r.configure())
    }
    fn activate(&mut self) -> Result<(), BackendError> {
        each!(self, r => r.activate())
    }
    fn deactivate(&mut self) -> Result<(), BackendError> {
        each!(self, r => r.deactivate())
    }
    fn shutdown(&mut self) -> Result<(), BackendError> {
        each!(self, r => r.shutdown())
    }
}

/// The pacing handle of whichever backend paces.
#[derive(Debug)]
pub enum BackendPacing<'a> {
    /// The lockstep simulator.
    Sim(&'a mut ShmRig),
}

impl ErrorType for BackendPacing<'_> {
    type Error = BackendError;
}

impl RigPacing for BackendPacing<'_> {
    #[inline]
    fn await_period(&mut self) -> Result<(), BackendError> {
        match self {
            BackendPacing::Sim(r) => r.await_period().map_err(BackendError::Sim),
        }
    }
    fn real_time(&self) -> bool {
        match self {
            BackendPacing::Sim(r) => r.real_time(),
        }
    }
}

/// The truth tap of a simulated backend.
#[derive(Debug)]
pub enum BackendTruth<'a> {
    /// The simulator's truth.
    Sim(&'a mut ShmRig),
}

impl TruthTap for BackendTruth<'_> {
    #[inline]
    fn truth(&mut self) -> Option<TruthState> {
        match self {
            BackendTruth::Sim(r) => r.truth(),
        }
    }
}

impl Rig for Backend {
    // No backend has an enable output or an e-stop input yet; the DAS1602 and CANopen ones
    // will (their variants then join enums like `BackendPacing`).
    type Enable<'a> = Unsupported<BackendError>;
    type Estop<'a> = Unsupported<BackendError>;
    type Truth<'a> = BackendTruth<'a>;
    type Pacing<'a> = BackendPacing<'a>;

    fn enable_output(&mut self) -> Option<Self::Enable<'_>> {
        None
    }
    fn estop_input(&mut self) -> Option<Self::Estop<'_>> {
        None
    }
    #[inline]
    fn truth_tap(&mut self) -> Option<Self::Truth<'_>> {
        match self {
            Backend::Sim(r) => Some(BackendTruth::Sim(r)),
        }
    }
    #[inline]
    fn rig_pacing(&mut self) -> Option<Self::Pacing<'_>> {
        match self {
            Backend::Sim(r) => r.rig_pacing().map(BackendPacing::Sim),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_backend_this_build_lacks_is_a_clear_error_naming_the_feature() {
        let mut config = Config::embedded_default();
        for (kind, name) in [
            (BackendKind::Das1602, "das1602"),
            (BackendKind::Canopen, "canopen"),
        ] {
            config.backend.kind = kind;
            let e = connect(&config, Path::new("/nonexistent"), None)
                .unwrap_err()
                .to_string();
            assert!(e.contains(&format!("`backend.kind` = \"{name}\"")), "{e}");
            assert!(e.contains("\"sim\""), "{e}");
            if !cfg!(any(feature = "das1602", feature = "canopen")) {
                assert!(e.contains(&format!("--features {name}")), "{e}");
            }
        }
    }
}
