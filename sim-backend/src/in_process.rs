//! [`InProcessRig`]: the simulated rig behind the HAL traits inside the calling process,
//! with the lockstep semantics of `eha_hal::shm::ShmRig` (see there), so the daemon's loop
//! can be unit-tested without processes or shared memory. It paces the loop (the plant
//! advances one period in `await_period` after each command) and has a truth tap.

use eha_hal::msg::{SAMPLE_VALID, SampleMsg};
use eha_hal::pacing::RigPacing;
use eha_hal::{
    Actuator, ErrorKind, ErrorType, Lifecycle, LifecycleState, PositionSensor, Rig, Sample,
    SampleStatus, TruthState, TruthTap, Unsupported,
};
use thiserror::Error;

use crate::rig::{Output, SimError, SimRig, SimRigConfig};

/// Errors of [`InProcessRig`], with the same kinds `ShmRig` reports for the same misuse.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[non_exhaustive]
pub enum InProcessError {
    /// An operation was called in a lifecycle state that does not allow it.
    #[error("`{op}` refused in state {state:?}: {needs}")]
    NotActive {
        /// The refused operation, e.g. `write`.
        op: &'static str,
        /// The state the rig was in.
        state: LifecycleState,
        /// What the operation requires, e.g. the state to reach first.
        needs: &'static str,
    },
    /// A pump command was NaN or infinite; nothing was applied.
    #[error("pump command {volts} V is not a finite number")]
    NonFiniteCommand {
        /// The rejected command [V].
        volts: f64,
    },
    /// A second `write` in a period that already has its command.
    #[error(
        "period {seq} is already commanded: in lockstep read the next sample before writing again"
    )]
    AlreadyCommanded {
        /// The period that was already commanded.
        seq: u64,
    },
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
    /// A command for the current period was given; the next `await_period` advances.
    pending: Option<f64>,
    /// The sequence number `read` returned last (for `status.stale`).
    last_read: Option<u64>,
    resolution: f64,
    max_volts: f64,
}

impl InProcessRig {
    /// Builds the rig, unconfigured; `configure` resets it to sample 0.
    pub fn new(cfg: SimRigConfig) -> Result<Self, SimError> {
        let resolution = cfg.sensor.resolution;
        let max_volts = cfg.max_volts;
        Ok(Self {
            rig: SimRig::new(cfg)?,
            state: LifecycleState::Unconfigured,
            current: None,
            pending: None,
            last_read: None,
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
        let valid = m.flags & SAMPLE_VALID != 0;
        Sample {
            seq: m.seq,
            t: m.t_ns as f64 * 1e-9,
            position: if valid {
                m.counts as f64 * self.resolution
            } else {
                f64::NAN
            },
            status: SampleStatus {
                valid,
                stale: self.last_read == Some(m.seq),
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
        let out = self.current.unwrap_or_else(|| self.rig.last());
        let sample = self.decode(&out.sample);
        self.last_read = Some(sample.seq);
        Ok(sample)
    }
}

impl RigPacing for InProcessRig {
    /// Steps the plant one period with the command given, if any.
    fn await_period(&mut self) -> Result<(), InProcessError> {
        self.require("await_period", &OPEN_STATES, "configure the rig first")?;
        if let Some(volts) = self.pending.take() {
            self.current = Some(self.rig.step(volts));
        }
        Ok(())
    }
}

impl Actuator for InProcessRig {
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
        self.last_read = None;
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

impl Rig for InProcessRig {
    type Enable<'a> = Unsupported<InProcessError>;
    type Estop<'a> = Unsupported<InProcessError>;
    type Truth<'a> = &'a mut InProcessRig;
    type Pacing<'a> = &'a mut InProcessRig;

    fn enable_output(&mut self) -> Option<Self::Enable<'_>> {
        None
    }
    fn estop_input(&mut self) -> Option<Self::Estop<'_>> {
        None
    }
    fn truth_tap(&mut self) -> Option<Self::Truth<'_>> {
        Some(self)
    }
    fn rig_pacing(&mut self) -> Option<Self::Pacing<'_>> {
        Some(self)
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
