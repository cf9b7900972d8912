//! Helpers for tests of controllers in closed loop (feature `test-util`, and this crate's own
//! unit tests): not part of the run-time API.

use nalgebra::Vector3;

use crate::controller::{ControlInput, Controller};
use crate::estimator::StateEstimate;
use crate::model::design::DiscreteModel;
use crate::reference::RefSample;

/// A reference held at `r` [m]: zero speed and acceleration.
pub fn still(r: f64) -> RefSample {
    RefSample {
        r,
        dr: 0.0,
        d2r: 0.0,
    }
}

/// What a controller sees at time `t` [s] with the reference held at `r` [m] now and next,
/// the position `y` [m] measured, an estimate of `y` at rest (zero speed and acceleration) and
/// no previous command.
pub fn input_at_rest(t: f64, r: f64, y: f64) -> ControlInput {
    ControlInput {
        t,
        reference: still(r),
        reference_next: still(r),
        measured: y,
        estimate: StateEstimate {
            x: y,
            v: 0.0,
            a: 0.0,
        },
        u_prev: 0.0,
    }
}

/// One tick of [`regulate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegulationTick {
    /// Tick number, from 0.
    pub k: usize,
    /// Position measured at the tick, `y_k = C x_k` [m].
    pub y: f64,
    /// The controller's command `u_k` [V] (no limits applied).
    pub u: f64,
    /// The state after the command, `x_{k+1} = A x_k + B u_k` (position [m], speed [m/s],
    /// acceleration [m/s^2] for the Appendix C models).
    pub x_next: Vector3<f64>,
}

/// Steps `ctrl` in closed loop with the linear model `m` (`x_{k+1} = A x_k + B u_k`,
/// `y_k = C x_k`, period `m.ts`) for `ticks` ticks from `x0`, the reference held at 0
/// (regulation from a displaced start); the controller sees [`input_at_rest`] of each
/// measurement. `each` is called once per tick, in order.
pub fn regulate(
    ctrl: &mut dyn Controller,
    m: &DiscreteModel,
    x0: Vector3<f64>,
    ticks: usize,
    mut each: impl FnMut(RegulationTick),
) {
    let mut x = x0;
    for k in 0..ticks {
        let y = (m.c * x)[0];
        let u = ctrl.step(&input_at_rest(k as f64 * m.ts, 0.0, y));
        x = m.a * x + m.b * u;
        each(RegulationTick { k, y, u, x_next: x });
    }
}
