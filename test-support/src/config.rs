//! The shipped rig configuration with the variations tests make.

use std::path::Path;

use eha_config::{Config, ControllerKind, H2Config, ReferenceConfig, SimMode, StateSpaceConfig};

/// The text of `config/shipped/sim.toml`, the built-in simulated rig.
pub fn shipped_toml() -> &'static str {
    eha_config::EMBEDDED_SIM
}

/// The shipped configuration's text with `from` replaced by `to` (every occurrence), for tests
/// of what a hand-edited file gives. Panics when `from` is not in the file, so a test does not
/// silently run the unedited file after the shipped one changed.
pub fn shipped_toml_replacing(from: &str, to: &str) -> String {
    let text = shipped_toml();
    assert!(
        text.contains(from),
        "`{from}` is not in config/shipped/sim.toml any more: update the test"
    );
    text.replace(from, to)
}

/// A builder over the shipped configuration ([`Config::embedded_default`]); [`TestConfig::build`]
/// validates the result as `ehad` would.
#[derive(Debug, Clone)]
pub struct TestConfig {
    config: Config,
}

impl Default for TestConfig {
    fn default() -> Self {
        Self::shipped()
    }
}

impl TestConfig {
    /// The shipped rig as it is.
    pub fn shipped() -> TestConfig {
        TestConfig {
            config: Config::embedded_default(),
        }
    }

    /// `backend.sim.mode`.
    pub fn mode(mut self, mode: SimMode) -> TestConfig {
        self.config.backend.sim.mode = mode;
        self
    }

    /// Lockstep: the simulator advances one period per command, so runs are fast and
    /// deterministic.
    pub fn lockstep(self) -> TestConfig {
        self.mode(SimMode::Lockstep)
    }

    /// `backend.sim.instance`: the shared-memory instance (see [`crate::unique_instance`]).
    pub fn instance(mut self, instance: &str) -> TestConfig {
        self.config.backend.sim.instance = instance.to_string();
        self
    }

    /// `backend.sim.spawn = false`: the test starts the simulator itself.
    pub fn own_simulator(mut self) -> TestConfig {
        self.config.backend.sim.spawn = false;
        self
    }

    /// `run.duration` [s].
    pub fn duration(mut self, seconds: f64) -> TestConfig {
        self.config.run.duration = seconds;
        self
    }

    /// `controller.kind`.
    pub fn controller(mut self, kind: ControllerKind) -> TestConfig {
        self.config.controller.kind = kind;
        self
    }

    /// `reference`.
    pub fn reference(mut self, reference: ReferenceConfig) -> TestConfig {
        self.config.reference = reference;
        self
    }

    /// `recording.dir`, without the MCAP file (CSV only, faster).
    pub fn recordings_in(mut self, dir: &Path) -> TestConfig {
        self.config.recording.dir = dir.display().to_string();
        self.config.recording.mcap = false;
        self
    }

    /// `loop.cpu` unset: no pinning (test machines have few cores, shared with other tests).
    pub fn unpinned(mut self) -> TestConfig {
        self.config.control_loop.cpu = None;
        self
    }

    /// A hand-made `[controller.h2]` pair, so that every controller can be built: a
    /// first-order reference model `xr+ = 0.9 xr + 0.1 r`, `yr = xr`, and a PI on e2
    /// (`xk+ = xk + e2`, `u = 20 xk + 2000 e2`). Not a designed controller: it only has to
    /// be valid and stable enough for switching and allocation tests.
    pub fn with_hand_made_h2(mut self) -> TestConfig {
        let one = |v: f64| vec![vec![v]];
        self.config.controller.h2 = Some(H2Config {
            reference_model: StateSpaceConfig {
                a: one(0.9),
                b: one(0.1),
                c: one(1.0),
                d: one(0.0),
            },
            feedback: StateSpaceConfig {
                a: one(1.0),
                b: one(1.0),
                c: one(20.0),
                d: one(2000.0),
            },
        });
        self
    }

    /// Any other edit.
    pub fn edit(mut self, f: impl FnOnce(&mut Config)) -> TestConfig {
        f(&mut self.config);
        self
    }

    /// The configuration, validated; panics with the validation message if an edit made it
    /// invalid.
    pub fn build(self) -> Config {
        self.config
            .check("test configuration")
            .unwrap_or_else(|e| panic!("{e}"));
        self.config
    }

    /// [`TestConfig::build`], also written as TOML to `path` (for `--config`).
    pub fn write(self, path: &Path) -> Config {
        let config = self.build();
        std::fs::write(path, config.to_toml_string())
            .unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
        config
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_variations_validate_and_round_trip() {
        let c = TestConfig::shipped()
            .lockstep()
            .instance("t1-x-0")
            .own_simulator()
            .duration(0.5)
            .controller(ControllerKind::H2)
            .with_hand_made_h2()
            .unpinned()
            .build();
        assert_eq!(c.backend.sim.mode, SimMode::Lockstep);
        assert_eq!(c.controller.kind, ControllerKind::H2);
        let back = Config::from_toml_str(&c.to_toml_string(), "round trip").unwrap();
        assert_eq!(back, c);
    }

    #[test]
    #[should_panic(expected = "not in config/shipped/sim.toml")]
    fn a_replacement_that_misses_panics() {
        shipped_toml_replacing("no such text", "x");
    }
}
