//! Range checks that serde's types cannot express. Each failure names the TOML field, its
//! value and what is accepted.

use crate::{Config, ConfigError, NoiseKind, ReferenceConfig};

/// A failed check, before the origin (file name) is attached.
#[derive(Debug)]
pub(crate) struct Violation {
    field: String,
    value: String,
    expected: String,
}

impl Violation {
    pub(crate) fn with_origin(self, origin: &str) -> ConfigError {
        ConfigError::Invalid {
            origin: origin.to_string(),
            field: self.field,
            value: self.value,
            expected: self.expected,
        }
    }
}

fn bad(
    field: impl Into<String>,
    value: impl std::fmt::Display,
    expected: impl Into<String>,
) -> Violation {
    Violation {
        field: field.into(),
        value: value.to_string(),
        expected: expected.into(),
    }
}

fn positive(field: &str, v: f64) -> Result<(), Violation> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(field, v, "a finite number > 0"))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), Violation> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(bad(field, v, "a finite number >= 0"))
    }
}

fn finite(field: &str, v: f64) -> Result<(), Violation> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(bad(field, v, "a finite number"))
    }
}

/// iceoryx2 service names are built from the instance: keep it to a safe alphabet.
/// Checks a matrix given as rows: `rows` x `cols` (None: any count, at least one), finite.
fn matrix(
    field: &str,
    m: &[Vec<f64>],
    rows: Option<usize>,
    cols: Option<usize>,
) -> Result<(usize, usize), Violation> {
    let n = m.len();
    if n == 0 || rows.is_some_and(|r| r != n) {
        let want = rows.map_or("at least one row".to_string(), |r| format!("{r} rows"));
        return Err(bad(field, format!("{n} rows"), want));
    }
    let width = cols.unwrap_or(m[0].len());
    for (i, row) in m.iter().enumerate() {
        if row.len() != width || width == 0 {
            return Err(bad(
                format!("{field}[{i}]"),
                format!("{} columns", row.len()),
                format!("{} columns (as the other rows)", width.max(1)),
            ));
        }
        for (j, v) in row.iter().enumerate() {
            finite(&format!("{field}[{i}][{j}]"), *v)?;
        }
    }
    Ok((n, width))
}

/// A state-space block with `inputs` inputs and `outputs` outputs; returns its order.
fn state_space(
    field: &str,
    ss: &crate::StateSpaceConfig,
    inputs: usize,
    outputs: usize,
) -> Result<usize, Violation> {
    let (n, _) = matrix(&format!("{field}.a"), &ss.a, None, None)?;
    matrix(&format!("{field}.a"), &ss.a, Some(n), Some(n))?;
    matrix(&format!("{field}.b"), &ss.b, Some(n), Some(inputs))?;
    matrix(&format!("{field}.c"), &ss.c, Some(outputs), Some(n))?;
    matrix(&format!("{field}.d"), &ss.d, Some(outputs), Some(inputs))?;
    Ok(n)
}

/// The largest controller order the run-time H2 controller accepts (full order for the EHA
/// with a reference model is 4; the limit keeps the loop's fixed buffers small).
pub const MAX_H2_ORDER: usize = 8;

fn validate_h2(field: &str, h2: &crate::H2Config) -> Result<(), Violation> {
    let nr = state_space(
        &format!("{field}.reference_model"),
        &h2.reference_model,
        1,
        1,
    )?;
    let nk = state_space(&format!("{field}.feedback"), &h2.feedback, 1, 1)?;
    for (name, n) in [("reference_model", nr), ("feedback", nk)] {
        if n > MAX_H2_ORDER {
            return Err(bad(
                format!("{field}.{name}.a"),
                format!("order {n}"),
                format!("order at most {MAX_H2_ORDER}"),
            ));
        }
    }
    if h2.reference_model.d[0][0] != 0.0 {
        return Err(bad(
            format!("{field}.reference_model.d[0][0]"),
            h2.reference_model.d[0][0],
            "0 (the reference model must be strictly proper)",
        ));
    }
    Ok(())
}

fn validate_smc(field: &str, smc: &crate::SmcConfig, ts: f64) -> Result<(), Violation> {
    finite(&format!("{field}.surface[0]"), smc.surface[0])?;
    finite(&format!("{field}.surface[1]"), smc.surface[1])?;
    if !(smc.q.is_finite() && smc.q > 0.0 && smc.q * ts < 1.0) {
        return Err(bad(
            format!("{field}.q"),
            smc.q,
            format!("0 < q < 1/Ts = {} 1/s", 1.0 / ts),
        ));
    }
    positive(&format!("{field}.epsilon"), smc.epsilon)
}

fn instance_name(field: &str, s: &str) -> Result<(), Violation> {
    let ok = !s.is_empty()
        && s.len() <= 64
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if ok {
        Ok(())
    } else {
        Err(bad(
            field,
            format!("{s:?}"),
            "1 to 64 characters from A-Z a-z 0-9 _ -",
        ))
    }
}

impl Config {
    pub(crate) fn validate(&self) -> Result<(), Violation> {
        if self.schema != 1 {
            return Err(bad(
                "schema",
                self.schema,
                "1 (the schema this build reads)",
            ));
        }
        self.validate_plant()?;
        self.validate_io()?;
        self.validate_loop_and_control()?;
        self.validate_reference()?;
        self.validate_supervisor()?;
        self.validate_backend_and_run()
    }

    fn validate_supervisor(&self) -> Result<(), Violation> {
        let s = &self.supervisor;
        let half = self.plant.stroke / 2.0;
        if !(s.soft_min.is_finite() && s.soft_min > -half && s.soft_min < 0.0) {
            return Err(bad(
                "supervisor.soft_min",
                s.soft_min,
                format!("a position in (-{half}, 0) m: inside the stroke, below mid-stroke"),
            ));
        }
        if !(s.soft_max.is_finite() && s.soft_max < half && s.soft_max > 0.0) {
            return Err(bad(
                "supervisor.soft_max",
                s.soft_max,
                format!("a position in (0, {half}) m: inside the stroke, above mid-stroke"),
            ));
        }
        if !(self.plant.x0 > s.soft_min && self.plant.x0 < s.soft_max) {
            return Err(bad(
                "plant.x0",
                self.plant.x0,
                format!(
                    "a start inside the soft limits [{}, {}] m",
                    s.soft_min, s.soft_max
                ),
            ));
        }
        positive("supervisor.min_ferror", s.min_ferror)?;
        non_negative("supervisor.ferror_per_speed", s.ferror_per_speed)?;
        for (field, v) in [
            ("supervisor.stale_periods", s.stale_periods),
            ("supervisor.frozen_periods", s.frozen_periods),
        ] {
            if !(1..=100_000).contains(&v) {
                return Err(bad(field, v, "1 to 100000 periods"));
            }
        }
        let max_volts = self.actuator.max_volts;
        if !(s.frozen_min_volts.is_finite()
            && s.frozen_min_volts > 0.0
            && s.frozen_min_volts <= max_volts)
        {
            return Err(bad(
                "supervisor.frozen_min_volts",
                s.frozen_min_volts,
                format!("a command in (0, {max_volts}] V (actuator.max_volts)"),
            ));
        }
        if !(s.jump_speed_factor.is_finite() && s.jump_speed_factor >= 1.0) {
            return Err(bad(
                "supervisor.jump_speed_factor",
                s.jump_speed_factor,
                "a factor >= 1 (below 1 the pump's own top speed would trip it)",
            ));
        }
        positive("supervisor.saturation_trip_s", s.saturation_trip_s)?;
        positive("supervisor.slew_v_per_period", s.slew_v_per_period)?;
        if let Some(t) = s.slew_trip_s {
            positive("supervisor.slew_trip_s", t)?;
        }
        if !(1..=crate::MAX_OVERRUN_BURST).contains(&s.overrun_burst) {
            return Err(bad(
                "supervisor.overrun_burst",
                s.overrun_burst,
                format!("1 to {} overruns", crate::MAX_OVERRUN_BURST),
            ));
        }
        if !(s.overrun_burst..=1_000_000).contains(&s.overrun_window) {
            return Err(bad(
                "supervisor.overrun_window",
                s.overrun_window,
                format!(
                    "{} (supervisor.overrun_burst) to 1000000 periods",
                    s.overrun_burst
                ),
            ));
        }
        Ok(())
    }

    fn validate_plant(&self) -> Result<(), Violation> {
        self.eha_params()
            .validate()
            .map_err(|e| bad(plant_field(e.field), e.value, e.expected))?;
        let p = &self.plant;
        let half = p.stroke / 2.0;
        if !(p.x0.is_finite() && p.x0.abs() < half) {
            return Err(bad(
                "plant.x0",
                p.x0,
                format!("a position inside the stroke, |x0| < {half}"),
            ));
        }
        if !(1..=1000).contains(&p.substeps) {
            return Err(bad(
                "plant.substeps",
                p.substeps,
                "an integer from 1 to 1000",
            ));
        }
        non_negative("plant.motor_lag", p.motor_lag)?;
        let d = &p.drift;
        if !(d.amplitude.is_finite() && (0.0..1.0).contains(&d.amplitude)) {
            return Err(bad(
                "plant.drift.amplitude",
                d.amplitude,
                "a fraction in [0, 1)",
            ));
        }
        for (i, f) in d.freq_hz.iter().enumerate() {
            non_negative(&format!("plant.drift.freq_hz[{i}]"), *f)?;
        }
        for (i, ph) in d.phase.iter().enumerate() {
            finite(&format!("plant.drift.phase[{i}]"), *ph)?;
        }
        Ok(())
    }

    fn validate_io(&self) -> Result<(), Violation> {
        let s = &self.sensor;
        positive("sensor.resolution", s.resolution)?;
        if s.resolution > 1e-3 {
            return Err(bad(
                "sensor.resolution",
                s.resolution,
                "at most 1e-3 m per count",
            ));
        }
        if s.delay_samples > 1000 {
            return Err(bad(
                "sensor.delay_samples",
                s.delay_samples,
                "at most 1000 periods",
            ));
        }
        non_negative("sensor.noise.amplitude", s.noise.amplitude)?;
        if s.noise.kind == NoiseKind::None && s.noise.amplitude != 0.0 {
            return Err(bad(
                "sensor.noise.amplitude",
                s.noise.amplitude,
                "0 when sensor.noise.kind = \"none\"",
            ));
        }
        let a = &self.actuator;
        if !(2..=24).contains(&a.dac_bits) {
            return Err(bad(
                "actuator.dac_bits",
                a.dac_bits,
                "an integer from 2 to 24",
            ));
        }
        Ok(())
    }

    fn validate_loop_and_control(&self) -> Result<(), Violation> {
        let l = &self.control_loop;
        if !(l.rate_hz.is_finite() && l.rate_hz > 0.0 && l.rate_hz <= 20_000.0) {
            return Err(bad("loop.rate_hz", l.rate_hz, "a rate in (0, 20000] Hz"));
        }
        if !(1..=99).contains(&l.priority) {
            return Err(bad(
                "loop.priority",
                l.priority,
                "a SCHED_FIFO priority from 1 to 99",
            ));
        }
        if let Some(cpu) = l.cpu
            && cpu >= 1024
        {
            return Err(bad("loop.cpu", cpu, "a CPU index below 1024"));
        }
        let c = &self.controller.hinf_pi_ff;
        finite("controller.hinf_pi_ff.kp", c.kp)?;
        finite("controller.hinf_pi_ff.ki", c.ki)?;
        finite("controller.hinf_pi_ff.kff", c.kff)?;
        finite("controller.hinf_pi_ff.g", c.g)?;
        let c = &self.controller.pid;
        finite("controller.pid.kp", c.kp)?;
        finite("controller.pid.ki", c.ki)?;
        finite("controller.pid.kd", c.kd)?;
        positive(
            "controller.pid.derivative_filter_hz",
            c.derivative_filter_hz,
        )?;
        if let Some(h2) = &self.controller.h2 {
            validate_h2("controller.h2", h2)?;
        }
        validate_smc("controller.rsmc", &self.controller.rsmc, self.period())?;
        validate_smc(
            "controller.wang_smc",
            &self.controller.wang_smc,
            self.period(),
        )?;
        for (i, q) in self.estimator.q.iter().enumerate() {
            non_negative(&format!("estimator.q[{i}]"), *q)?;
        }
        if let Some(r) = self.estimator.r {
            positive("estimator.r", r)?;
        }
        Ok(())
    }

    fn validate_reference(&self) -> Result<(), Violation> {
        let half = self.plant.stroke / 2.0;
        match &self.reference {
            ReferenceConfig::D4 { scale } => {
                // D.4 ends at 0.1 * scale: it must stay inside the stroke.
                if !(scale.is_finite() && *scale > 0.0 && 0.1 * scale < half) {
                    return Err(bad(
                        "reference.scale",
                        scale,
                        format!("a number > 0 with 0.1 * scale inside the half stroke {half} m"),
                    ));
                }
            }
            ReferenceConfig::QuasiStep { steps, ramp } => {
                if !(ramp.is_finite() && *ramp > 0.0 && *ramp <= 3600.0) {
                    return Err(bad("reference.ramp", ramp, "a ramp time in (0, 3600] s"));
                }
                if steps.is_empty() || steps.len() > 256 {
                    return Err(bad(
                        "reference.steps",
                        steps.len(),
                        "1 to 256 [time, level] pairs",
                    ));
                }
                let mut last = f64::NEG_INFINITY;
                for (i, [t, level]) in steps.iter().enumerate() {
                    if !(t.is_finite() && *t >= 0.0 && *t <= 1e7 && *t > last) {
                        return Err(bad(
                            format!("reference.steps[{i}][0]"),
                            t,
                            "a time in [0, 1e7] s, increasing from step to step",
                        ));
                    }
                    if !(level.is_finite() && level.abs() < half) {
                        return Err(bad(
                            format!("reference.steps[{i}][1]"),
                            level,
                            format!("a level inside the half stroke {half} m"),
                        ));
                    }
                    last = *t;
                }
            }
            ReferenceConfig::Sine { amplitude, freq_hz } => {
                // r = A (1 - cos) spans [0, 2A].
                if !(amplitude.is_finite() && *amplitude > 0.0 && 2.0 * amplitude < half) {
                    return Err(bad(
                        "reference.amplitude",
                        amplitude,
                        format!("a number > 0 with 2 * amplitude inside the half stroke {half} m"),
                    ));
                }
                // Below Nyquist (the loop cannot sample more), and no faster than the pump
                // can move the piston: the peak speed of A (1 - cos 2 pi f t) is 2 pi f A.
                let nyquist = 0.5 * self.control_loop.rate_hz;
                let v_max = self.eha_params().max_speed();
                let f_speed = v_max / (2.0 * std::f64::consts::PI * amplitude);
                let f_max = nyquist.min(f_speed);
                if !(freq_hz.is_finite() && *freq_hz > 0.0 && *freq_hz < f_max) {
                    return Err(bad(
                        "reference.freq_hz",
                        freq_hz,
                        format!(
                            "a frequency in (0, {f_max:.4}) Hz: below Nyquist ({nyquist} Hz) and \
                             with the peak speed 2 pi f amplitude below the piston's {v_max:.4} m/s"
                        ),
                    ));
                }
            }
            ReferenceConfig::Csv { path } => {
                if path.is_empty() {
                    return Err(bad("reference.path", "\"\"", "the path of a CSV file"));
                }
            }
            ReferenceConfig::SteppedSine {
                amplitude,
                freqs_rad_s,
                cycles,
                settle_cycles,
                settle_s,
            } => {
                // r = A (1 - cos) spans [0, 2A].
                if !(amplitude.is_finite() && *amplitude > 0.0 && 2.0 * amplitude < half) {
                    return Err(bad(
                        "reference.amplitude",
                        amplitude,
                        format!("a number > 0 with 2 * amplitude inside the half stroke {half} m"),
                    ));
                }
                let max = eha_control::reference::MAX_FREQUENCIES;
                if freqs_rad_s.is_empty() || freqs_rad_s.len() > max {
                    return Err(bad(
                        "reference.freqs_rad_s",
                        format!("{} frequencies", freqs_rad_s.len()),
                        format!("1 to {max} frequencies"),
                    ));
                }
                // Below Nyquist, pi / Ts: a sine the loop cannot sample measures nothing.
                let nyquist = std::f64::consts::PI * self.control_loop.rate_hz;
                for (i, w) in freqs_rad_s.iter().enumerate() {
                    if !(w.is_finite() && *w > 0.0 && *w < nyquist) {
                        return Err(bad(
                            format!("reference.freqs_rad_s[{i}]"),
                            w,
                            format!("a frequency in (0, {nyquist:.1}) rad/s (below Nyquist)"),
                        ));
                    }
                }
                if !(1..=100_000).contains(cycles) {
                    return Err(bad(
                        "reference.cycles",
                        cycles,
                        "1 to 100000 measured periods per frequency",
                    ));
                }
                if *settle_cycles > 100_000 {
                    return Err(bad(
                        "reference.settle_cycles",
                        settle_cycles,
                        "0 to 100000 settling periods per frequency",
                    ));
                }
                if !(settle_s.is_finite() && *settle_s >= 0.0 && *settle_s <= 3600.0) {
                    return Err(bad(
                        "reference.settle_s",
                        settle_s,
                        "a settling time in [0, 3600] s",
                    ));
                }
            }
            ReferenceConfig::Chirp {
                amplitude,
                f0_hz,
                f1_hz,
                duration,
            } => {
                // r = A (1 - cos) spans [0, 2A].
                if !(amplitude.is_finite() && *amplitude > 0.0 && 2.0 * amplitude < half) {
                    return Err(bad(
                        "reference.amplitude",
                        amplitude,
                        format!("a number > 0 with 2 * amplitude inside the half stroke {half} m"),
                    ));
                }
                // Below Nyquist: a sweep past it aliases.
                let nyquist = 0.5 * self.control_loop.rate_hz;
                if !(f0_hz.is_finite() && *f0_hz >= 0.0 && *f0_hz < nyquist) {
                    return Err(bad(
                        "reference.f0_hz",
                        f0_hz,
                        format!("a frequency in [0, {nyquist}) Hz (below Nyquist)"),
                    ));
                }
                if !(f1_hz.is_finite() && *f1_hz > 0.0 && *f1_hz < nyquist) {
                    return Err(bad(
                        "reference.f1_hz",
                        f1_hz,
                        format!("a frequency in (0, {nyquist}) Hz (below Nyquist)"),
                    ));
                }
                if !(duration.is_finite() && *duration > 0.0 && *duration <= 86_400.0) {
                    return Err(bad(
                        "reference.duration",
                        duration,
                        "a sweep time in (0, 86400] s",
                    ));
                }
            }
        }
        Ok(())
    }

    /// The directories and limits of the files a request may name.
    fn validate_control_files(&self) -> Result<(), Violation> {
        let c = &self.control;
        for (field, dirs) in [
            ("control.reference_dirs", &c.reference_dirs),
            ("control.gains_dirs", &c.gains_dirs),
        ] {
            if dirs.len() > 16 {
                return Err(bad(
                    field,
                    format!("{} directories", dirs.len()),
                    "0 to 16 directories",
                ));
            }
            for (i, d) in dirs.iter().enumerate() {
                let p = std::path::Path::new(d);
                let lexical = p.components().all(|c| {
                    matches!(
                        c,
                        std::path::Component::RootDir | std::path::Component::Normal(_)
                    )
                });
                if !p.is_absolute() || !lexical || p.parent().is_none() {
                    return Err(bad(
                        format!("{field}[{i}]"),
                        format!("{d:?}"),
                        "an absolute directory path without `.` or `..`, not `/`",
                    ));
                }
            }
        }
        if !(1024..=1 << 30).contains(&c.max_file_bytes) {
            return Err(bad(
                "control.max_file_bytes",
                c.max_file_bytes,
                "1024 to 1073741824 bytes",
            ));
        }
        if !(10..=600_000).contains(&c.file_timeout_ms) {
            return Err(bad(
                "control.file_timeout_ms",
                c.file_timeout_ms,
                "10 to 600000 ms",
            ));
        }
        if !(1..=86_400).contains(&c.idle_timeout_s) {
            return Err(bad(
                "control.idle_timeout_s",
                c.idle_timeout_s,
                "1 to 86400 s",
            ));
        }
        if c.service_user.is_empty() || c.service_user.contains(char::is_whitespace) {
            return Err(bad(
                "control.service_user",
                format!("{:?}", c.service_user),
                "a user name or numeric uid",
            ));
        }
        Ok(())
    }

    fn validate_backend_and_run(&self) -> Result<(), Violation> {
        let s = &self.backend.sim;
        instance_name("backend.sim.instance", &s.instance)?;
        for (field, v) in [
            ("backend.sim.connect_timeout_ms", s.connect_timeout_ms),
            ("backend.sim.sample_timeout_ms", s.sample_timeout_ms),
            ("backend.sim.peer_timeout_ms", s.peer_timeout_ms),
        ] {
            if !(1..=600_000).contains(&v) {
                return Err(bad(field, v, "1 to 600000 ms"));
            }
        }
        if s.spin_us > 10_000 {
            return Err(bad("backend.sim.spin_us", s.spin_us, "0 to 10000 us"));
        }
        let r = &self.run;
        if !(r.duration.is_finite() && r.duration > 0.0 && r.duration <= 86_400.0) {
            return Err(bad(
                "run.duration",
                r.duration,
                "a duration in (0, 86400] s",
            ));
        }
        if r.out_dir.is_empty() {
            return Err(bad("run.out_dir", "\"\"", "a directory path"));
        }
        let c = &self.control;
        if c.socket.is_empty() || c.socket.len() > 107 {
            return Err(bad(
                "control.socket",
                format!("{:?}", c.socket),
                "a socket path of 1 to 107 bytes",
            ));
        }
        for (field, group) in [
            ("control.operator_group", &c.operator_group),
            ("control.viewer_group", &c.viewer_group),
        ] {
            if group.is_empty() || group.contains(char::is_whitespace) {
                return Err(bad(
                    field,
                    format!("{group:?}"),
                    "a group name or numeric gid",
                ));
            }
        }
        if !(64..=1 << 20).contains(&c.max_request_bytes) {
            return Err(bad(
                "control.max_request_bytes",
                c.max_request_bytes,
                "64 to 1048576 bytes",
            ));
        }
        self.validate_control_files()?;
        let rec = &self.recording;
        if rec.dir.is_empty() {
            return Err(bad("recording.dir", "\"\"", "a directory path"));
        }
        if !(16..=1 << 24).contains(&rec.ring_capacity) {
            return Err(bad(
                "recording.ring_capacity",
                rec.ring_capacity,
                "16 to 16777216 records",
            ));
        }
        Ok(())
    }
}

/// Maps an `EhaParams` field to where it lives in the file.
fn plant_field(field: &str) -> String {
    match field {
        "max_volts" => "actuator.max_volts".to_string(),
        other => format!("plant.{other}"),
    }
}

#[cfg(test)]
mod supervisor_and_chirp_tests {
    use crate::{Config, ReferenceConfig, SupervisorConfig};

    fn field_of(c: &Config) -> String {
        c.check("t").unwrap_err().field().unwrap().to_string()
    }

    #[test]
    fn the_shipped_supervisor_section_is_the_default_and_may_be_omitted() {
        let shipped = Config::embedded_default();
        assert_eq!(shipped.supervisor, SupervisorConfig::default());
        let text = crate::EMBEDDED_SIM;
        let cut = text.find("[supervisor]").unwrap();
        let without = Config::from_toml_str(&text[..cut], "t").unwrap();
        assert_eq!(without.supervisor, SupervisorConfig::default());
        // A partial section keeps the other defaults.
        let partial = format!("{}[supervisor]\nmin_ferror = 0.02\n", &text[..cut]);
        let c = Config::from_toml_str(&partial, "t").unwrap();
        assert_eq!(c.supervisor.min_ferror, 0.02);
        assert_eq!(c.supervisor.soft_max, SupervisorConfig::default().soft_max);
        let typo = format!("{}[supervisor]\nmin_feror = 0.02\n", &text[..cut]);
        let e = Config::from_toml_str(&typo, "t").unwrap_err().to_string();
        assert!(e.contains("min_feror"), "{e}");
    }

    #[test]
    fn bad_supervisor_values_name_their_field() {
        let base = Config::embedded_default();
        type Spoil = fn(&mut SupervisorConfig);
        let cases: [(&str, Spoil); 11] = [
            ("supervisor.soft_max", |s| s.soft_max = 0.06),
            ("supervisor.soft_min", |s| s.soft_min = 0.01),
            ("supervisor.min_ferror", |s| s.min_ferror = 0.0),
            ("supervisor.ferror_per_speed", |s| s.ferror_per_speed = -1.0),
            ("supervisor.stale_periods", |s| s.stale_periods = 0),
            ("supervisor.frozen_min_volts", |s| s.frozen_min_volts = 11.0),
            ("supervisor.jump_speed_factor", |s| {
                s.jump_speed_factor = 0.9
            }),
            ("supervisor.saturation_trip_s", |s| {
                s.saturation_trip_s = f64::NAN
            }),
            ("supervisor.slew_trip_s", |s| s.slew_trip_s = Some(0.0)),
            ("supervisor.overrun_burst", |s| s.overrun_burst = 65),
            ("supervisor.overrun_window", |s| s.overrun_window = 5),
        ];
        for (field, spoil) in cases {
            let mut c = base.clone();
            spoil(&mut c.supervisor);
            assert_eq!(field_of(&c), field);
        }
        // The start must be inside the soft limits.
        let mut c = base.clone();
        c.plant.x0 = 0.057;
        assert_eq!(field_of(&c), "plant.x0");
    }

    #[test]
    fn a_chirp_reference_is_checked_against_the_stroke_and_nyquist() {
        let text = crate::EMBEDDED_SIM.replace(
            "kind = \"d4\"                      # d4 | quasi_step | sine | csv | stepped_sine | chirp\nscale = 0.2",
            "kind = \"chirp\"\namplitude = 0.002\nf0_hz = 0.5\nf1_hz = 20.0\nduration = 4.0",
        );
        let c = Config::from_toml_str(&text, "t").unwrap();
        assert_eq!(
            c.reference,
            ReferenceConfig::Chirp {
                amplitude: 0.002,
                f0_hz: 0.5,
                f1_hz: 20.0,
                duration: 4.0
            }
        );
        let chirp = |amplitude, f0_hz, f1_hz, duration| {
            let mut c = c.clone();
            c.reference = ReferenceConfig::Chirp {
                amplitude,
                f0_hz,
                f1_hz,
                duration,
            };
            c
        };
        assert!(chirp(0.002, 0.0, 20.0, 4.0).check("t").is_ok());
        assert_eq!(
            field_of(&chirp(0.031, 0.5, 20.0, 4.0)),
            "reference.amplitude"
        );
        assert_eq!(field_of(&chirp(0.002, -0.5, 20.0, 4.0)), "reference.f0_hz");
        assert_eq!(field_of(&chirp(0.002, 0.5, 500.0, 4.0)), "reference.f1_hz");
        assert_eq!(field_of(&chirp(0.002, 0.5, 0.0, 4.0)), "reference.f1_hz");
        assert_eq!(
            field_of(&chirp(0.002, 0.5, 20.0, 0.0)),
            "reference.duration"
        );
        let e = chirp(0.002, 0.5, 600.0, 4.0)
            .check("t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("600") && e.contains("Nyquist"), "{e}");
    }
}
