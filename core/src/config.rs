//! Experiment configs: RON files, `--set` overrides and validation.
//!
//! ```
//! use backdrive_core::config::Experiment;
//! let text = r#"(
//!     rate_hz: 10000.0, mode: Lockstep, duration_s: 0.5,
//!     controller: (plugin: "none", params: ()),
//! )"#;
//! let mut exp = Experiment::from_ron_str(text, "inline.ron").unwrap();
//! exp = exp.with_overrides(&["plant.backlash_eps=0.004".parse().unwrap()]).unwrap();
//! assert_eq!(exp.plant.backlash_eps, 0.004);
//! ```
//!
//! Every struct denies unknown fields. Parse errors name the file and `line:column`; validation
//! and override errors name the file and the dotted field path.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Errors reading, overriding or validating an experiment config.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// File could not be read.
    #[error("cannot read config {path}: {reason}")]
    Read {
        /// File.
        path: PathBuf,
        /// IO error (carried in the message, not as a source, so chains do not repeat it).
        reason: std::io::Error,
    },
    /// RON syntax or schema error at a position.
    #[error("{file}:{line}:{col}: {message}")]
    Parse {
        /// File.
        file: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        col: usize,
        /// ron's message (names the field).
        message: String,
    },
    /// A value is out of range or inconsistent.
    #[error("{file}: field `{field}`: {message}")]
    Invalid {
        /// File (or `--set` origin).
        file: String,
        /// Dotted path of the field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A `--set` override could not be applied.
    #[error("override `{spec}`: {message}")]
    Override {
        /// The override as given.
        spec: String,
        /// What is wrong.
        message: String,
    },
    /// The resolved config could not be serialised (a bug).
    #[error("cannot serialise config: {0}")]
    Serialize(String),
}

/// How the driver advances time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mode {
    /// Advance exactly one control period per received command; deterministic.
    Lockstep,
    /// Advance by the wall clock.
    Realtime,
}

/// How a process waits for the peer's next message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum WaitStrategy {
    /// Busy-poll: lowest latency, occupies a core.
    Spin,
    /// Block on an iceoryx2 event after every publish.
    Event,
    /// Busy-poll up to `spin_us`, then block on the event.
    SpinThenWait {
        /// Spin budget before blocking [µs].
        spin_us: u32,
    },
}

/// Two-inertia plant with backlash (Table I of Yamada & Fujimoto by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantConfig {
    /// Motor-side inertia J_M [kg m²].
    pub j_m: f64,
    /// Motor-side viscous friction D_M [Nms/rad].
    pub d_m: f64,
    /// Torsional stiffness K [Nm/rad].
    pub k: f64,
    /// Load-side inertia J_L [kg m²].
    pub j_l: f64,
    /// Load-side viscous friction D_L [Nms/rad].
    pub d_l: f64,
    /// Backlash half-width ε [rad]; 0 removes the dead zone.
    pub backlash_eps: f64,
    /// Bandwidth of the current loop, a first-order lag from T_M* to T_M [Hz].
    pub current_loop_hz: f64,
    /// Encoder resolution in bits per revolution; `None` = no quantisation.
    pub encoder_bits: Option<u32>,
    /// Largest RK4 substep [s]; each control period is split into equal substeps no longer.
    pub max_substep_s: f64,
    /// Force-sensor channel options.
    pub force_sensor: ForceSensorConfig,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            j_m: 1.03e-3,
            d_m: 8.00e-3,
            k: 99.0,
            j_l: 0.870e-3,
            d_l: 1.71e-3,
            backlash_eps: 6.0e-3,
            current_loop_hz: 1000.0,
            encoder_bits: Some(20),
            max_substep_s: 1.0e-5,
            force_sensor: ForceSensorConfig::default(),
        }
    }
}

/// Force-sensor channel (measures d_L).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ForceSensorConfig {
    /// Standard deviation of additive Gaussian noise [Nm].
    pub noise_std: f64,
    /// Delay in samples.
    pub delay_samples: u32,
    /// Seed of the noise generator.
    pub seed: u64,
}

/// A step of the external load torque.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepProfile {
    /// Amplitude [Nm].
    pub amplitude: f64,
    /// Start time [s].
    pub start_s: f64,
    /// End time [s] (exclusive).
    pub end_s: f64,
}

/// A sine component of the external load torque.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SineProfile {
    /// Amplitude [Nm].
    pub amplitude: f64,
    /// Frequency [Hz].
    pub frequency_hz: f64,
    /// Phase [rad].
    pub phase_rad: f64,
}

/// External load torque d_L: the sum of the components, through an optional low-pass.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DisturbanceConfig {
    /// Step component.
    pub step: Option<StepProfile>,
    /// Constant offset [Nm].
    pub constant: f64,
    /// Sine component.
    pub sine: Option<SineProfile>,
    /// Cutoff of the first-order low-pass the raw profile goes through [Hz]; `None` = none.
    pub lowpass_hz: Option<f64>,
}

impl Default for DisturbanceConfig {
    fn default() -> Self {
        Self {
            step: None,
            constant: 0.0,
            sine: None,
            lowpass_hz: Some(500.0),
        }
    }
}

/// Which plug-in runs and with which parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Plug-in name (file `lib<name>.so` in the plug-in directories) or a path.
    pub plugin: String,
    /// The plug-in's own parameters; it validates them.
    #[serde(default = "empty_params")]
    pub params: serde_json::Value,
}

fn empty_params() -> serde_json::Value {
    serde_json::Value::Object(Default::default())
}

/// Where results go.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputsConfig {
    /// Per-cycle CSV trace.
    pub trace: Option<PathBuf>,
    /// MCAP recording of every service.
    pub record: Option<PathBuf>,
}

/// One experiment: plant, disturbance, loop and controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// Namespace of every service of this bench; unique per running bench.
    #[serde(default)]
    pub instance: Option<String>,
    /// Control rate [Hz].
    pub rate_hz: f64,
    /// Lockstep or real time.
    pub mode: Mode,
    /// Length of the run [s].
    pub duration_s: f64,
    /// How the scheduler waits for samples.
    #[serde(default = "default_wait")]
    pub wait: WaitStrategy,
    /// How long each process waits for its peer at start [s].
    #[serde(default = "default_startup_timeout")]
    pub startup_timeout_s: f64,
    /// Plant model.
    #[serde(default)]
    pub plant: PlantConfig,
    /// External load torque.
    #[serde(default)]
    pub disturbance: DisturbanceConfig,
    /// Active controller.
    pub controller: ControllerConfig,
    /// Controller that takes over when the active one faults (default: zero torque).
    #[serde(default)]
    pub fallback: Option<ControllerConfig>,
    /// Cycles over which the command blends from the old controller's output to the new one's
    /// after a swap (0: the new output applies at once).
    #[serde(default = "default_blend")]
    pub blend_cycles: u32,
    /// Controller swaps and parameter changes at given cycles (deterministic, e.g. for replay).
    #[serde(default)]
    pub schedule: Vec<ScheduledChange>,
    /// Extra directories searched for plug-ins (before the executable's own directory).
    #[serde(default)]
    pub plugin_dirs: Vec<PathBuf>,
    /// Output files.
    #[serde(default)]
    pub outputs: OutputsConfig,
}

fn default_blend() -> u32 {
    20
}

/// A change applied by the scheduler at the start of cycle `cycle`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledChange {
    /// Cycle at which it takes effect.
    pub cycle: u64,
    /// What changes.
    pub change: Change,
}

/// A controller change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Change {
    /// Swap to another controller.
    Switch(ControllerConfig),
    /// Change parameters of the active controller (merged into its current ones).
    Set(serde_json::Value),
}

fn default_wait() -> WaitStrategy {
    WaitStrategy::SpinThenWait { spin_us: 20 }
}

fn default_startup_timeout() -> f64 {
    20.0
}

/// One `path=value` override from the command line.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// Dotted field path, e.g. `disturbance.step.amplitude`.
    pub path: String,
    /// Value as RON text (plain words are taken as strings / enum variants).
    pub value: String,
}

impl std::str::FromStr for Override {
    type Err = ConfigError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (p, v) = s.split_once('=').ok_or_else(|| ConfigError::Override {
            spec: s.to_string(),
            message: "expected <field.path>=<value>".into(),
        })?;
        if p.trim().is_empty() {
            return Err(ConfigError::Override {
                spec: s.to_string(),
                message: "empty field path".into(),
            });
        }
        Ok(Override {
            path: p.trim().to_string(),
            value: v.trim().to_string(),
        })
    }
}

impl std::fmt::Display for Override {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}={}", self.path, self.value)
    }
}

impl Experiment {
    /// Reads, parses and validates a RON file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|reason| ConfigError::Read {
            path: path.to_path_buf(),
            reason,
        })?;
        Self::from_ron_str(&text, &path.display().to_string())
    }

    /// Parses and validates RON text; `file` names it in errors.
    pub fn from_ron_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let mut exp: Experiment = ron::from_str(text).map_err(|e| {
            let (line, col) = (e.span.start.line, e.span.start.col);
            let mut message = e.code.to_string();
            if let Some(f) = field_at(text, line, col)
                && !message.contains(&format!("`{f}`"))
            {
                message = format!("field `{f}`: {message}");
            }
            ConfigError::Parse {
                file: file.to_string(),
                line,
                col,
                message,
            }
        })?;
        exp.normalize();
        exp.validate(file)?;
        Ok(exp)
    }

    /// Parses the JSON form the launcher hands to child processes.
    pub fn from_json_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let exp: Experiment = serde_json::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.to_string(),
            line: e.line(),
            col: e.column(),
            message: e.to_string(),
        })?;
        exp.validate(file)?;
        Ok(exp)
    }

    /// The JSON form for child processes.
    pub fn to_json(&self) -> Result<String, ConfigError> {
        serde_json::to_string_pretty(self).map_err(|e| ConfigError::Serialize(e.to_string()))
    }

    /// The resolved config as RON, e.g. for recordings and summaries.
    pub fn to_ron(&self) -> Result<String, ConfigError> {
        ron::ser::to_string_pretty(self, ron::ser::PrettyConfig::default())
            .map_err(|e| ConfigError::Serialize(e.to_string()))
    }

    /// Applies `--set` overrides; the result is validated like a file.
    pub fn with_overrides(&self, overrides: &[Override]) -> Result<Self, ConfigError> {
        let mut tree =
            serde_json::to_value(self).map_err(|e| ConfigError::Serialize(e.to_string()))?;
        for o in overrides {
            let err = |message: String| ConfigError::Override {
                spec: o.to_string(),
                message,
            };
            let value = parse_override_value(&o.value);
            let mut node = &mut tree;
            let parts: Vec<&str> = o.path.split('.').collect();
            for (i, part) in parts.iter().enumerate() {
                let here = parts[..i].join(".");
                let last = i + 1 == parts.len();
                node = match node {
                    serde_json::Value::Object(map) => {
                        // Plug-in parameters are free-form: new keys are allowed there and the
                        // plug-in rejects the unknown ones itself.
                        let free = here == "controller.params";
                        if !(map.contains_key(*part) || free && last) {
                            let known: Vec<&String> = map.keys().collect();
                            return Err(err(format!(
                                "no field `{part}` in `{}` (fields: {known:?})",
                                if here.is_empty() { "<top>" } else { &here }
                            )));
                        }
                        map.entry(part.to_string())
                            .or_insert(serde_json::Value::Null)
                    }
                    serde_json::Value::Null => {
                        return Err(err(format!(
                            "`{here}` is None; set it as a whole, e.g. --set '{here}=(...)'"
                        )));
                    }
                    _ => {
                        return Err(err(format!(
                            "`{here}` is a value, it has no field `{part}`"
                        )));
                    }
                };
            }
            *node = value;
        }
        let mut exp: Experiment =
            serde_json::from_value(tree).map_err(|e| ConfigError::Override {
                spec: overrides
                    .iter()
                    .map(|o| o.to_string())
                    .collect::<Vec<_>>()
                    .join(" "),
                message: e.to_string(),
            })?;
        exp.normalize();
        exp.validate("--set")?;
        Ok(exp)
    }

    /// RON's `()` reads as JSON null: treat it as "no parameters".
    fn normalize(&mut self) {
        let fix = |p: &mut serde_json::Value| {
            if p.is_null() {
                *p = empty_params();
            }
        };
        fix(&mut self.controller.params);
        if let Some(f) = &mut self.fallback {
            fix(&mut f.params);
        }
        for c in &mut self.schedule {
            match &mut c.change {
                Change::Switch(cc) => fix(&mut cc.params),
                Change::Set(v) => fix(v),
            }
        }
    }

    /// Number of control cycles in the run.
    pub fn cycles(&self) -> u64 {
        (self.duration_s * self.rate_hz).round() as u64
    }

    /// Control period [s].
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Checks ranges and consistency; errors name `file` and the field.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let bad = |field: &str, message: String| ConfigError::Invalid {
            file: file.to_string(),
            field: field.to_string(),
            message,
        };
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(field, format!("must be a finite number > 0, got {v}")))
            }
        };
        let non_negative = |field: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(bad(field, format!("must be a finite number >= 0, got {v}")))
            }
        };
        positive("rate_hz", self.rate_hz)?;
        if self.rate_hz > 100_000.0 {
            return Err(bad(
                "rate_hz",
                format!("{} Hz is above the supported 100 kHz", self.rate_hz),
            ));
        }
        positive("duration_s", self.duration_s)?;
        if self.cycles() == 0 {
            return Err(bad("duration_s", "shorter than one control period".into()));
        }
        positive("startup_timeout_s", self.startup_timeout_s)?;
        if let Some(i) = &self.instance
            && (i.is_empty()
                || i.len() > 64
                || !i
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_'))
        {
            return Err(bad(
                "instance",
                format!("`{i}`: use 1 to 64 characters of [A-Za-z0-9_-]"),
            ));
        }
        let p = &self.plant;
        positive("plant.j_m", p.j_m)?;
        non_negative("plant.d_m", p.d_m)?;
        non_negative("plant.k", p.k)?;
        positive("plant.j_l", p.j_l)?;
        non_negative("plant.d_l", p.d_l)?;
        non_negative("plant.backlash_eps", p.backlash_eps)?;
        positive("plant.current_loop_hz", p.current_loop_hz)?;
        positive("plant.max_substep_s", p.max_substep_s)?;
        if let Some(b) = p.encoder_bits
            && !(1..=40).contains(&b)
        {
            return Err(bad(
                "plant.encoder_bits",
                format!("must be 1..=40 or None, got {b}"),
            ));
        }
        non_negative("plant.force_sensor.noise_std", p.force_sensor.noise_std)?;
        let d = &self.disturbance;
        if let Some(s) = &d.step {
            if !s.amplitude.is_finite() {
                return Err(bad("disturbance.step.amplitude", "must be finite".into()));
            }
            non_negative("disturbance.step.start_s", s.start_s)?;
            if s.end_s <= s.start_s || s.end_s.is_nan() {
                return Err(bad(
                    "disturbance.step.end_s",
                    format!("must be after start_s ({}), got {}", s.start_s, s.end_s),
                ));
            }
        }
        if !d.constant.is_finite() {
            return Err(bad("disturbance.constant", "must be finite".into()));
        }
        if let Some(s) = &d.sine {
            non_negative("disturbance.sine.frequency_hz", s.frequency_hz)?;
        }
        if let Some(f) = d.lowpass_hz {
            positive("disturbance.lowpass_hz", f)?;
        }
        if self.controller.plugin.is_empty() {
            return Err(bad("controller.plugin", "empty plug-in name".into()));
        }
        if !self.controller.params.is_object() {
            return Err(bad(
                "controller.params",
                "must be a struct like (k_p: 1.0) or ()".into(),
            ));
        }
        if let Some(f) = &self.fallback
            && (f.plugin.is_empty() || !f.params.is_object())
        {
            return Err(bad(
                "fallback",
                "needs a plug-in and struct parameters".into(),
            ));
        }
        let mut last = 0;
        for (i, c) in self.schedule.iter().enumerate() {
            let field = format!("schedule[{i}].cycle");
            if c.cycle == 0 || c.cycle < last {
                return Err(bad(
                    &field,
                    format!("cycles must be >= 1 and ascending, got {}", c.cycle),
                ));
            }
            last = c.cycle;
            match &c.change {
                Change::Switch(cc) if !cc.params.is_object() => {
                    return Err(bad(
                        &format!("schedule[{i}].change"),
                        "parameters must be a struct".into(),
                    ));
                }
                Change::Set(v) if !v.is_object() => {
                    return Err(bad(
                        &format!("schedule[{i}].change"),
                        "Set takes a struct like (k_p: 40.0)".into(),
                    ));
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// The instance name, or a per-process unique default.
    pub fn instance_or_default(&self) -> String {
        self.instance
            .clone()
            .unwrap_or_else(|| format!("bd{}", std::process::id()))
    }

    /// The controller's parameters as the JSON text plug-ins receive.
    pub fn controller_params_json(&self) -> String {
        self.controller.params.to_string()
    }
}

/// The field name written before `line:col` in RON text (`name:` on that line), if any.
fn field_at(text: &str, line: usize, col: usize) -> Option<String> {
    let l = text.lines().nth(line.checked_sub(1)?)?;
    let upto: String = l.chars().take(col.saturating_sub(1)).collect();
    let before = upto.rsplit_once(':')?.0.trim_end();
    let name: String = before
        .chars()
        .rev()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    (!name.is_empty() && !name.chars().next()?.is_ascii_digit()).then_some(name)
}

/// Parses an override value: RON (numbers, strings, lists, maps, structs, `None`, `Some(..)`,
/// enum variants) into JSON with serde's external enum tagging — `Realtime` becomes
/// "Realtime", `Switch((plugin: "none"))` becomes `{"Switch": {"plugin": "none"}}`. RON's own
/// self-describing parse would drop variant names. Anything unparsable is taken as a string.
pub fn parse_override_value(v: &str) -> serde_json::Value {
    ron_to_json(v).unwrap_or_else(|_| serde_json::Value::String(v.trim().to_string()))
}

/// Converts RON text to JSON, keeping enum variant names (see [`parse_override_value`]).
pub fn ron_to_json(text: &str) -> Result<serde_json::Value, String> {
    let mut p = RonParser {
        s: text.as_bytes(),
        i: 0,
    };
    let v = p.value()?;
    p.ws();
    if p.i != p.s.len() {
        return Err(format!("unexpected `{}` at byte {}", &text[p.i..], p.i));
    }
    Ok(v)
}

struct RonParser<'a> {
    s: &'a [u8],
    i: usize,
}

impl RonParser<'_> {
    fn ws(&mut self) {
        loop {
            while self.i < self.s.len() && self.s[self.i].is_ascii_whitespace() {
                self.i += 1;
            }
            if self.s[self.i..].starts_with(b"//") {
                while self.i < self.s.len() && self.s[self.i] != b'\n' {
                    self.i += 1;
                }
            } else {
                return;
            }
        }
    }
    fn peek(&mut self) -> Option<u8> {
        self.ws();
        self.s.get(self.i).copied()
    }
    fn eat(&mut self, c: u8) -> bool {
        if self.peek() == Some(c) {
            self.i += 1;
            true
        } else {
            false
        }
    }
    fn ident(&mut self) -> Option<String> {
        self.ws();
        let start = self.i;
        while self.i < self.s.len()
            && (self.s[self.i].is_ascii_alphanumeric() || self.s[self.i] == b'_')
        {
            self.i += 1;
        }
        if self.i > start && !self.s[start].is_ascii_digit() {
            Some(String::from_utf8_lossy(&self.s[start..self.i]).into_owned())
        } else {
            self.i = start;
            None
        }
    }
    /// After `(`: is the content `ident:` (a struct)?
    fn struct_ahead(&mut self) -> bool {
        let save = self.i;
        let r = self.ident().is_some() && self.peek() == Some(b':');
        self.i = save;
        r
    }
    fn seq(&mut self, close: u8) -> Result<Vec<serde_json::Value>, String> {
        let mut out = Vec::new();
        loop {
            if self.eat(close) {
                return Ok(out);
            }
            out.push(self.value()?);
            if !self.eat(b',') {
                if self.eat(close) {
                    return Ok(out);
                }
                return Err(format!(
                    "expected `,` or `{}` at byte {}",
                    close as char, self.i
                ));
            }
        }
    }
    fn fields(&mut self, close: u8) -> Result<serde_json::Value, String> {
        let mut m = serde_json::Map::new();
        loop {
            if self.eat(close) {
                return Ok(serde_json::Value::Object(m));
            }
            let key = match self.peek() {
                Some(b'"') => match self.value()? {
                    serde_json::Value::String(k) => k,
                    _ => unreachable!(),
                },
                _ => self
                    .ident()
                    .ok_or_else(|| format!("expected a field name at byte {}", self.i))?,
            };
            if !self.eat(b':') {
                return Err(format!("expected `:` after `{key}`"));
            }
            m.insert(key, self.value()?);
            if !self.eat(b',') {
                if self.eat(close) {
                    return Ok(serde_json::Value::Object(m));
                }
                return Err(format!(
                    "expected `,` or `{}` at byte {}",
                    close as char, self.i
                ));
            }
        }
    }
    /// `(...)`: a struct becomes an object, `()` an empty object, `(x)` x, a tuple an array.
    fn parens(&mut self) -> Result<serde_json::Value, String> {
        if self.struct_ahead() {
            return self.fields(b')');
        }
        let mut items = self.seq(b')')?;
        Ok(match items.len() {
            0 => serde_json::Value::Object(Default::default()),
            1 => items.remove(0),
            _ => serde_json::Value::Array(items),
        })
    }
    fn value(&mut self) -> Result<serde_json::Value, String> {
        use serde_json::Value as V;
        match self.peek() {
            None => Err("unexpected end".into()),
            Some(b'"') => {
                self.i += 1;
                let mut out = String::new();
                loop {
                    let c = *self.s.get(self.i).ok_or("unterminated string")?;
                    self.i += 1;
                    match c {
                        b'"' => return Ok(V::String(out)),
                        b'\\' => {
                            let e = *self.s.get(self.i).ok_or("unterminated string")?;
                            self.i += 1;
                            out.push(match e {
                                b'n' => '\n',
                                b't' => '\t',
                                other => other as char,
                            });
                        }
                        _ => {
                            // Copy a whole UTF-8 sequence.
                            let start = self.i - 1;
                            let mut end = self.i;
                            while end < self.s.len() && (self.s[end] & 0xC0) == 0x80 {
                                end += 1;
                            }
                            out.push_str(&String::from_utf8_lossy(&self.s[start..end]));
                            self.i = end;
                        }
                    }
                }
            }
            Some(b'[') => {
                self.i += 1;
                Ok(V::Array(self.seq(b']')?))
            }
            Some(b'{') => {
                self.i += 1;
                self.fields(b'}')
            }
            Some(b'(') => {
                self.i += 1;
                self.parens()
            }
            Some(c) if c == b'-' || c == b'+' || c == b'.' || c.is_ascii_digit() => {
                let start = self.i;
                while self.i < self.s.len()
                    && (self.s[self.i].is_ascii_alphanumeric() || b"+-._".contains(&self.s[self.i]))
                {
                    self.i += 1;
                }
                let t = String::from_utf8_lossy(&self.s[start..self.i]).replace('_', "");
                if let Ok(n) = t.parse::<i64>() {
                    Ok(V::from(n))
                } else if let Ok(n) = t.parse::<u64>() {
                    Ok(V::from(n))
                } else {
                    let f: f64 = t.parse().map_err(|_| format!("bad number `{t}`"))?;
                    serde_json::Number::from_f64(f)
                        .map(V::Number)
                        .ok_or_else(|| format!("`{t}` is not a finite number"))
                }
            }
            Some(_) => {
                let id = self
                    .ident()
                    .ok_or_else(|| format!("unexpected character at byte {}", self.i))?;
                match id.as_str() {
                    "true" => return Ok(V::Bool(true)),
                    "false" => return Ok(V::Bool(false)),
                    "None" => return Ok(V::Null),
                    _ => {}
                }
                if self.eat(b'(') {
                    let inner = self.parens()?;
                    if id == "Some" {
                        return Ok(inner);
                    }
                    let mut m = serde_json::Map::new();
                    m.insert(id, inner);
                    Ok(V::Object(m))
                } else {
                    Ok(V::String(id))
                }
            }
        }
    }
}

/// Directories searched for plug-ins: the config's, then `$BACKDRIVE_PLUGIN_PATH`
/// (colon-separated), then the directory of the running executable.
pub fn plugin_search_dirs(exp: &Experiment, config_dir: Option<&Path>) -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = exp
        .plugin_dirs
        .iter()
        .map(|d| match config_dir {
            Some(base) if d.is_relative() => base.join(d),
            _ => d.clone(),
        })
        .collect();
    if let Ok(p) = std::env::var("BACKDRIVE_PLUGIN_PATH") {
        dirs.extend(std::env::split_paths(&p));
    }
    if let Ok(exe) = std::env::current_exe()
        && let Some(dir) = exe.parent()
    {
        dirs.push(dir.to_path_buf());
    }
    dirs
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIN: &str = r#"(rate_hz: 1000.0, mode: Lockstep, duration_s: 0.1,
        controller: (plugin: "pd_torsional", params: (k_p: 31.2, k_d: 0.243)))"#;

    #[test]
    fn parses_params_as_json_object() {
        let e = Experiment::from_ron_str(MIN, "t.ron").unwrap();
        assert_eq!(e.controller.params["k_p"], serde_json::json!(31.2));
        assert_eq!(e.cycles(), 100);
    }

    #[test]
    fn unknown_field_names_file_position_and_field() {
        let text = "(rate_hz: 1000.0, mode: Lockstep, duration_s: 0.1,\n plant: (j_mm: 1.0),\n controller: (plugin: \"none\"))";
        let err = Experiment::from_ron_str(text, "bad.ron")
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("bad.ron:2:"), "{err}");
        assert!(err.contains("j_mm"), "{err}");
    }

    #[test]
    fn type_errors_name_the_field() {
        let text = "(\n  rate_hz: \"fast\",\n  mode: Lockstep, duration_s: 0.1,\n  controller: (plugin: \"none\"))";
        let err = Experiment::from_ron_str(text, "t.ron")
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("t.ron:2:") && err.contains("`rate_hz`"),
            "{err}"
        );
    }

    #[test]
    fn validation_names_field() {
        let text = MIN.replace("duration_s: 0.1", "duration_s: -1.0");
        let err = Experiment::from_ron_str(&text, "x.ron")
            .unwrap_err()
            .to_string();
        assert!(err.contains("x.ron") && err.contains("duration_s"), "{err}");
    }

    #[test]
    fn overrides_apply_and_validate() {
        let e = Experiment::from_ron_str(MIN, "t.ron").unwrap();
        let o: Vec<Override> = [
            "rate_hz=10000",
            "mode=Realtime",
            "wait=SpinThenWait(spin_us: 5)",
            "controller.params.k_p=40",
            "disturbance.step=(amplitude: 0.03, start_s: 0.0, end_s: 1.0)",
        ]
        .iter()
        .map(|s| s.parse().unwrap())
        .collect();
        let e2 = e.with_overrides(&o).unwrap();
        assert_eq!(e2.rate_hz, 10000.0);
        assert_eq!(e2.mode, Mode::Realtime);
        assert_eq!(e2.wait, WaitStrategy::SpinThenWait { spin_us: 5 });
        assert_eq!(e2.controller.params["k_p"], serde_json::json!(40));
        assert_eq!(e2.disturbance.step.as_ref().unwrap().amplitude, 0.03);
        let e3 = e
            .with_overrides(&[
                r#"schedule=[(cycle: 5, change: Switch((plugin: "none", params: ()))), (cycle: 9, change: Set((k_p: 2)))]"#.parse().unwrap(),
                r#"plugin_dirs=["/a", "/b"]"#.parse().unwrap(),
                "plant.encoder_bits=None".parse().unwrap(),
            ])
            .unwrap();
        assert_eq!(e3.schedule.len(), 2);
        assert_eq!(
            e3.schedule[0].change,
            Change::Switch(ControllerConfig {
                plugin: "none".into(),
                params: serde_json::json!({})
            })
        );
        assert_eq!(
            e3.schedule[1].change,
            Change::Set(serde_json::json!({"k_p": 2}))
        );
        assert_eq!(e3.plugin_dirs.len(), 2);
        assert_eq!(e3.plant.encoder_bits, None);
        let bad = e
            .with_overrides(&["plant.nope=1".parse().unwrap()])
            .unwrap_err()
            .to_string();
        assert!(bad.contains("nope") && bad.contains("plant"), "{bad}");
        let bad = e
            .with_overrides(&["rate_hz=-5".parse().unwrap()])
            .unwrap_err()
            .to_string();
        assert!(bad.contains("rate_hz"), "{bad}");
        let bad = e
            .with_overrides(&["mode=Sideways".parse().unwrap()])
            .unwrap_err()
            .to_string();
        assert!(bad.contains("Sideways"), "{bad}");
    }

    #[test]
    fn json_round_trip_is_lossless() {
        let e = Experiment::from_ron_str(MIN, "t.ron").unwrap();
        let back = Experiment::from_json_str(&e.to_json().unwrap(), "j").unwrap();
        assert_eq!(e, back);
        let ron_back = Experiment::from_ron_str(&e.to_ron().unwrap(), "r").unwrap();
        assert_eq!(e, ron_back);
    }
}
