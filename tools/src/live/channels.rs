//! The Foxglove channels of the live view: the recording's topics with the recording's
//! `ros2msg` schemas and `cdr` bodies (so one Foxglove layout serves a live bench and its
//! recording alike), plus `/backdrive/live`, one flat message per shown cycle with what the
//! layout plots side by side (Δθ with ±ε, ω_L and the model's ω, torque, lateness).
//!
//! Why the recording's CDR and not Foxglove's own schema types: the payloads are `#[repr(C)]`
//! with naturally aligned fields, so their CDR body is their bytes after the 4-byte header
//! (no encoder, no per-field code), Foxglove decodes `cdr` + `ros2msg` natively, and the
//! topics, field names and message paths of a layout are then the same as in a recording.
//! Events also go to `/backdrive/log` as `foxglove.Log` (the SDK's own schema), which is what
//! Foxglove's Log panel lists.

use crate::recording::ros2::{self, EventMsg};
use crate::recording::schema::{CDR_LE, Kind, Pod, bytes_of, schema_text};
use backdrive_core::control::ControlEvent;
use backdrive_core::sample::{ActuatorCommand, GroundTruth, LoopStats, MAX_JOINTS};
use foxglove::messages::{Log, Timestamp, log};
use foxglove::{Channel, ChannelBuilder, RawChannel, Schema};
use std::sync::Arc;

/// Topic of the events as `foxglove.Log` lines, which Foxglove's Log panel lists.
pub const LOG_TOPIC: &str = "/backdrive/log";
/// Topic of the derived message.
pub const LIVE_TOPIC: &str = "/backdrive/live";
/// Schema name of the derived message.
pub const LIVE_SCHEMA: &str = "backdrive_msgs/msg/LiveView";

/// The per-joint fields of the derived message: joint 0's unsuffixed after `time` (the names
/// a one-joint bench always had), then, after the loop's [`LOOP_FIELDS`], again for joints 1
/// to `MAX_JOINTS − 1` with the trace's `_j` suffix (`dtheta_1`, …, `torque_motor_1`,
/// `dtheta_2`, …). Flat fields of one message, because Foxglove's Plot panel addresses a field
/// as simply as `/backdrive/live.dtheta_2`, and one message keeps every joint of a cycle
/// together.
const JOINT_FIELDS: [&str; 7] = [
    "dtheta",
    "eps_upper",
    "eps_lower",
    "omega_l",
    "omega_model",
    "torque_ref",
    "torque_motor",
];

/// The loop's fields, after joint 0's.
const LOOP_FIELDS: [&str; 2] = ["lateness_us", "compute_us"];

/// Index of the first field after joint 0's and the loop's (joint 1's `dtheta_1`).
const JOINTS_FROM: usize = 1 + JOINT_FIELDS.len() + LOOP_FIELDS.len();

/// Number of `float64` fields of the derived message.
pub const LIVE_VALUES: usize = JOINTS_FROM + JOINT_FIELDS.len() * (MAX_JOINTS - 1);

/// Every `float64` field of the derived message, in order.
pub fn live_fields() -> Vec<String> {
    let mut v: Vec<String> = std::iter::once(&"time")
        .chain(&JOINT_FIELDS)
        .chain(&LOOP_FIELDS)
        .map(|f| f.to_string())
        .collect();
    for j in 1..MAX_JOINTS {
        v.extend(JOINT_FIELDS.iter().map(|f| format!("{f}_{j}")));
    }
    v
}

/// The `ros2msg` text of `/backdrive/live`.
pub fn live_schema_text() -> String {
    let mut s = String::from(
        "# One cycle of the live view: delta theta against +-eps, load velocity against the model's,\n# torque (joint 0 unsuffixed, joint j suffixed _j), loop lateness and compute time.\n# NaN where the cycle's command or loop statistics were not seen, and for joints the bench\n# does not have.\nuint64 cycle\n",
    );
    for f in live_fields() {
        s.push_str(&format!("float64 {f}\n"));
    }
    s
}

/// One derived message: every joint of a cycle's ground truth with that cycle's command and
/// loop statistics when they were seen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveView {
    /// The cycle (the ground truth's).
    pub cycle: u64,
    /// The fields of [`live_fields`], in order.
    pub values: [f64; LIVE_VALUES],
}

/// One joint's [`JOINT_FIELDS`] (NaN for a joint the bench does not have).
fn joint_values(
    g: &GroundTruth,
    c: Option<&ActuatorCommand>,
    eps: f64,
    j: usize,
) -> [f64; JOINT_FIELDS.len()] {
    let nan = f64::NAN;
    // Joint 0 always (as before there were joints); others only if the bench has them.
    if j > 0 && j >= g.joint_count as usize {
        return [nan; JOINT_FIELDS.len()];
    }
    let x = &g.joints[j];
    [
        x.theta_m - x.theta_l,
        eps,
        -eps,
        x.omega_l,
        x.omega_model,
        c.map_or(nan, |c| c.torque_ref[j]),
        x.torque_motor,
    ]
}

impl LiveView {
    /// The view of ground truth `g` with its cycle's command `c` and statistics `l`;
    /// `eps[j]` is joint j's backlash half-width (NaN if unknown).
    pub fn of(
        g: &GroundTruth,
        c: Option<&ActuatorCommand>,
        l: Option<&LoopStats>,
        eps: &[f64; MAX_JOINTS],
    ) -> Self {
        let nan = f64::NAN;
        let mut values = [nan; LIVE_VALUES];
        values[0] = g.time;
        values[1..=JOINT_FIELDS.len()].copy_from_slice(&joint_values(g, c, eps[0], 0));
        values[JOINTS_FROM - 2] = l.map_or(nan, |l| l.lateness_ns as f64 / 1e3);
        values[JOINTS_FROM - 1] = l.map_or(nan, |l| l.compute_ns as f64 / 1e3);
        for (j, chunk) in values[JOINTS_FROM..]
            .chunks_exact_mut(JOINT_FIELDS.len())
            .enumerate()
        {
            chunk.copy_from_slice(&joint_values(g, c, eps[j + 1], j + 1));
        }
        Self {
            cycle: g.cycle,
            values,
        }
    }

    /// Its CDR message (header, then the fields; every one 8-byte aligned, so no padding).
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.clear();
        out.extend_from_slice(&CDR_LE);
        out.extend_from_slice(&self.cycle.to_le_bytes());
        for v in self.values {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
}

/// The channels the live process logs to.
pub struct Channels {
    /// `/backdrive/sensor`.
    pub sensor: Arc<RawChannel>,
    /// `/backdrive/command`.
    pub command: Arc<RawChannel>,
    /// `/backdrive/truth`.
    pub truth: Arc<RawChannel>,
    /// `/backdrive/loop_stats`.
    pub stats: Arc<RawChannel>,
    /// `/backdrive/events` (every event, never decimated).
    pub events: Arc<RawChannel>,
    /// [`LIVE_TOPIC`].
    pub live: Arc<RawChannel>,
    /// [`LOG_TOPIC`]: each event once more, as a log line.
    pub log: Channel<Log>,
    buf: Vec<u8>,
}

fn cdr_channel(topic: &str, schema: &str, text: String) -> anyhow::Result<Arc<RawChannel>> {
    ChannelBuilder::new(topic)
        .message_encoding("cdr")
        .schema(Schema::new(schema, "ros2msg", text.into_bytes()))
        .build_raw()
        .map_err(|e| anyhow::anyhow!("cannot create Foxglove channel {topic}: {e}"))
}

fn recorded(kind: Kind) -> anyhow::Result<Arc<RawChannel>> {
    let spec = kind.spec();
    cdr_channel(spec.topic, spec.schema, schema_text(kind))
}

impl Channels {
    /// Creates every channel (in Foxglove's default context, which the server serves).
    pub fn new() -> anyhow::Result<Self> {
        Ok(Self {
            sensor: recorded(Kind::Sensor)?,
            command: recorded(Kind::Command)?,
            truth: recorded(Kind::Truth)?,
            stats: recorded(Kind::LoopStats)?,
            events: recorded(Kind::Events)?,
            live: cdr_channel(LIVE_TOPIC, LIVE_SCHEMA, live_schema_text())?,
            log: ChannelBuilder::new(LOG_TOPIC).build::<Log>(),
            buf: Vec::with_capacity(512),
        })
    }

    /// Logs a fixed-layout payload on the channel of `kind` (sensor, command, truth or loop
    /// statistics): its bytes after the CDR header.
    pub fn pod<T: Pod>(&mut self, kind: Kind, v: &T) {
        let ch = match kind {
            Kind::Sensor => &self.sensor,
            Kind::Command => &self.command,
            Kind::Truth => &self.truth,
            Kind::LoopStats => &self.stats,
            Kind::Events | Kind::JointStates => return,
        };
        if !ch.has_sinks() {
            return;
        }
        self.buf.clear();
        self.buf.extend_from_slice(&CDR_LE);
        self.buf.extend_from_slice(bytes_of(v));
        ch.log(&self.buf);
    }

    /// Logs a control event, on `/backdrive/events` and as a log line.
    pub fn event(&mut self, e: &ControlEvent) {
        let m = EventMsg::of(e);
        self.buf.clear();
        if ros2::encode(&m, &mut self.buf).is_ok() {
            self.events.log(&self.buf);
        }
        self.log.log(&log_line(&m));
    }

    /// Logs a derived message.
    pub fn live(&mut self, v: &LiveView) {
        v.encode(&mut self.buf);
        self.live.log(&self.buf);
    }
}

/// An event as a log line: refusals are warnings, faults errors.
fn log_line(m: &EventMsg) -> Log {
    let level = match m.kind.as_str() {
        "refused" => log::Level::Warning,
        "fault" => log::Level::Error,
        _ => log::Level::Info,
    };
    Log {
        timestamp: Some(Timestamp::now()),
        level: level as i32,
        message: format!("cycle {}: {} {}", m.cycle, m.kind, m.detail),
        name: if m.plugin.is_empty() {
            "backdrive".into()
        } else {
            m.plugin.clone()
        },
        file: String::new(),
        line: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_derived_message_has_one_eight_byte_field_per_schema_line() {
        let mut g = GroundTruth {
            cycle: 7,
            time: 0.007,
            ..Default::default()
        };
        g.joints[0].theta_m = 0.010;
        g.joints[0].theta_l = 0.004;
        let v = LiveView::of(&g, None, None, &[0.006; MAX_JOINTS]);
        let mut b = Vec::new();
        v.encode(&mut b);
        let lines = live_schema_text()
            .lines()
            .filter(|l| !l.starts_with('#'))
            .count();
        assert_eq!(b.len(), 4 + 8 * lines);
        let f = |i: usize| f64::from_le_bytes(b[4 + 8 * i..12 + 8 * i].try_into().unwrap());
        assert_eq!(u64::from_le_bytes(b[4..12].try_into().unwrap()), 7);
        approx::assert_relative_eq!(f(2), 0.006, max_relative = 1e-12);
        assert_eq!((f(3), f(4)), (0.006, -0.006));
        assert!(f(7).is_nan(), "no command seen: torque_ref is NaN");
        assert_eq!(live_fields()[JOINTS_FROM], "dtheta_1");
        assert!(
            f(1 + JOINTS_FROM).is_nan(),
            "a one-joint bench has no joint 1"
        );
    }

    #[test]
    fn each_joint_has_its_suffixed_fields_with_its_own_eps() {
        let mut g = GroundTruth {
            cycle: 3,
            joint_count: 3,
            ..Default::default()
        };
        let mut c = ActuatorCommand::default();
        for j in 0..3 {
            g.joints[j].theta_m = 0.01 * (j + 1) as f64;
            g.joints[j].omega_l = 2.0 + j as f64;
            c.torque_ref[j] = -0.5 * j as f64;
        }
        let eps = [0.006, 0.003, 0.010, f64::NAN];
        let v = LiveView::of(&g, Some(&c), None, &eps);
        let names = live_fields();
        let field = |n: &str| v.values[names.iter().position(|x| x == n).unwrap()];
        assert_eq!(names.len(), LIVE_VALUES);
        for (j, suffix) in ["", "_1", "_2"].into_iter().enumerate() {
            let at = |base: &str| field(&format!("{base}{suffix}"));
            assert_eq!(at("dtheta"), 0.01 * (j + 1) as f64, "joint {j}");
            assert_eq!((at("eps_upper"), at("eps_lower")), (eps[j], -eps[j]));
            assert_eq!(at("omega_l"), 2.0 + j as f64);
            assert_eq!(at("torque_ref"), -0.5 * j as f64);
        }
        assert!(field("dtheta_3").is_nan() && field("torque_ref_3").is_nan());
    }

    /// The panels the layout tree shows, recursively.
    fn leaves(node: &serde_json::Value, out: &mut Vec<String>) {
        match node {
            serde_json::Value::String(id) => out.push(id.clone()),
            n => {
                leaves(&n["first"], out);
                leaves(&n["second"], out);
            }
        }
    }

    #[test]
    fn the_layout_shows_every_panel_and_plots_only_fields_the_channels_have() {
        let text = include_str!("../../../configs/foxglove/backdrive.layout.json");
        let layout: serde_json::Value = serde_json::from_str(text).unwrap();
        let panels = layout["configById"].as_object().unwrap();
        let mut shown = Vec::new();
        leaves(&layout["layout"], &mut shown);
        shown.sort();
        let mut configured: Vec<String> = panels.keys().cloned().collect();
        configured.sort();
        assert_eq!(shown, configured);
        let mut plotted = 0;
        let fields = live_fields();
        for (id, cfg) in panels.iter().filter(|(id, _)| id.starts_with("Plot!")) {
            for p in cfg["paths"].as_array().unwrap() {
                let v = p["value"].as_str().unwrap();
                let field = v
                    .strip_prefix(&format!("{LIVE_TOPIC}."))
                    .unwrap_or_else(|| panic!("{id}: {v}"));
                assert!(fields.iter().any(|f| f == field), "{id}: no field {field}");
                plotted += 1;
            }
        }
        assert_eq!(plotted, 15);
        assert_eq!(panels["Log!events"]["topicToRender"], LOG_TOPIC);
        assert!(panels.keys().any(|k| k.starts_with("Parameters!")));
    }
}
