//! [`InProcessRig`]: the simulated rig behind the HAL traits inside the calling process,
//! with the lockstep semantics of `eha_hal::shm::ShmRig` (see there), so the daemon's loop
//! can be unit-tested without processes or shared memory.

use eha_hal::msg::{SAMPLE_VALID, SampleMsg};
use eha_hal::{
    ErrorKind, ErrorType, Lifecycle, LifecycleState, PositionSensor, PumpActuator, Sample,
    SampleStatus, TruthState, TruthTap,
};
use thiserror::Error;

use crate::rig::{Output, SimError, SimRig, SimRigConfig};

/// Errors of [`InProcessRig`], with the same kinds `ShmRig` reports for the same misuse.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[non_exhaustive]
pub enum InProcessError {
    #[error("`{op}` refused in state {state:?}: {needs}")]
    NotActive {
        op: &'static str,
        state: LifecycleState,
        needs: &'static str,
    },
    #[error("pump command {volts} V is not a finite number")]
    NonFiniteCommand { volts: f64 },
    #[error(
        "period {seq} is already commanded: in lockstep read the next sample before writing again"
    )]
    AlreadyCommanded { seq: u64 },
}

impl eha_hal::Error for InProcessError {
    fn kind(&self) -> ErrorKind {
        match self {
            InProcessError::NotActive { .. } => ErrorKind::NotActive,
            InProcessError::NonFiniteCommand { .. } | InProcessError::AlreadyCommanded { .. } => {
                ErrorKind::InvalidData
            }
        }
    }
}

/// A [`SimRig`] driven in lockstep through the HAL traits.
#[derive(Debug)]
pub struct InProcessRig {
    rig: SimRig,
    state: LifecycleState,
    /// The current period's output (`None` before the first configure).
    current: Option<Output>,
    /// A command for the current period was given; the next `read` advances.
    pending: Option<f64>,
    resolution: f64,
    max_volts: f64,
}

impl InProcessRig {
    pub fn new(cfg: SimRigConfig) -> Result<Self, SimError> {
        let resolution = cfg.sensor.resolution;
        let max_volts = cfg.max_volts;
        Ok(Self {
            rig: SimRig::new(cfg)?,
            state: LifecycleState::Unconfigured,
            current: None,
            pending: None,
            resolution,
            max_volts,
        })
    }

    /// The rig inside, e.g. to look at its configuration.
    pub fn sim(&self) -> &SimRig {
        &self.rig
    }

    fn require(
        &self,
        op: &'static str,
        ok: &[LifecycleState],
        needs: &'static str,
    ) -> Result<(), InProcessError> {
        if ok.contains(&self.state) {
            Ok(())
        } else {
            Err(InProcessError::NotActive {
                op,
                state: self.state,
                needs,
            })
        }
    }

    fn decode(&self, m: &SampleMsg) -> Sample {
        let position = if m.flags & SAMPLE_VALID != 0 {
            m.counts as f64 * self.resolution
        } else {
            f64::NAN
        };
        Sample {
            seq: m.seq,
            t: m.t_ns as f64 * 1e-9,
            position,
            status: SampleStatus {
                valid: position.is_finite(),
                stale: false,
                device_fault: None,
            },
        }
    }
}

const OPEN_STATES: [LifecycleState; 2] = [LifecycleState::Inactive, LifecycleState::Active];

impl ErrorType for InProcessRig {
    type Error = InProcessError;
}

impl PositionSensor for InProcessRig {
    fn read(&mut self) -> Result<Sample, InProcessError> {
        self.require("read", &OPEN_STATES, "configure the rig first")?;
        if let Some(volts) = self.pending.take() {
            self.current = Some(self.rig.step(volts));
        }
        let out = self.current.unwrap_or_else(|| self.rig.last());
        Ok(self.decode(&out.sample))
    }
}

impl PumpActuator for InProcessRig {
    fn write(&mut self, volts: f64) -> Result<(), InProcessError> {
        self.require("write", &[LifecycleState::Active], "activate the rig first")?;
        if !volts.is_finite() {
            return Err(InProcessError::NonFiniteCommand { volts });
        }
        if self.pending.is_some() {
            return Err(InProcessError::AlreadyCommanded {
                seq: self.rig.seq(),
            });
        }
        self.pending = Some(volts.clamp(-self.max_volts, self.max_volts));
        Ok(())
    }

    fn write_safe(&mut self) -> Result<(), InProcessError> {
        match self.state {
            LifecycleState::Finalized => Err(InProcessError::NotActive {
                op: "write_safe",
                state: self.state,
                needs: "an open rig (this one is shut down)",
            }),
            LifecycleState::Unconfigured => Ok(()),
            _ => {
                if self.pending.is_none() {
                    self.pending = Some(0.0);
                }
                Ok(())
            }
        }
    }
}

impl Lifecycle for InProcessRig {
    fn state(&self) -> LifecycleState {
        self.state
    }

    fn configure(&mut self) -> Result<(), InProcessError> {
        self.require(
            "configure",
            &[LifecycleState::Unconfigured, LifecycleState::Inactive],
            "an unconfigured or inactive rig",
        )?;
        self.current = Some(self.rig.reset());
        self.pending = None;
        self.state = LifecycleState::Inactive;
        Ok(())
    }

    fn activate(&mut self) -> Result<(), InProcessError> {
        self.require("activate", &OPEN_STATES, "configure the rig first")?;
        self.state = LifecycleState::Active;
        Ok(())
    }

    fn deactivate(&mut self) -> Result<(), InProcessError> {
        self.require("deactivate", &OPEN_STATES, "configure the rig first")?;
        self.state = LifecycleState::Inactive;
        Ok(())
    }

    fn shutdown(&mut self) -> Result<(), InProcessError> {
        self.state = LifecycleState::Finalized;
        self.pending = None;
        Ok(())
    }
}

impl TruthTap for InProcessRig {
    /// The truth of the latest period the plant has reached (as `ShmRig`, where truth is
    /// published together with the sample).
    fn truth(&mut self) -> Option<TruthState> {
        let t = self.current?.truth;
        Some(TruthState {
            seq: t.seq,
            x: t.x,
            v: t.v,
            p1: t.p1,
            p2: t.p2,
            u_applied: t.u_applied,
        })
    }
}
