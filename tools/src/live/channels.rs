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
use backdrive_core::sample::{ActuatorCommand, GroundTruth, LoopStats};
use foxglove::messages::{Log, Timestamp, log};
use foxglove::{Channel, ChannelBuilder, RawChannel, Schema};
use std::sync::Arc;

/// Topic of the events as `foxglove.Log` lines, which Foxglove's Log panel lists.
pub const LOG_TOPIC: &str = "/backdrive/log";
/// Topic of the derived message.
pub const LIVE_TOPIC: &str = "/backdrive/live";
/// Schema name of the derived message.
pub const LIVE_SCHEMA: &str = "backdrive_msgs/msg/LiveView";

/// The derived message's fields, all `float64` after the cycle (names as in the schema).
const LIVE_FIELDS: [&str; 10] = [
    "time",
    "dtheta",
    "eps_upper",
    "eps_lower",
    "omega_l",
    "omega_model",
    "torque_ref",
    "torque_motor",
    "lateness_us",
    "compute_us",
];

/// The `ros2msg` text of `/backdrive/live`.
pub fn live_schema_text() -> String {
    let mut s = String::from(
        "# One cycle of the live view (joint 0): delta theta against +-eps, load velocity against the\n# model's, torque, loop lateness. NaN where the cycle's command or loop statistics were not seen.\nuint64 cycle\n",
    );
    for f in LIVE_FIELDS {
        s.push_str(&format!("float64 {f}\n"));
    }
    s
}

/// One derived message: joint 0 of a cycle's ground truth with that cycle's command and loop
/// statistics when they were seen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveView {
    /// The cycle (the ground truth's).
    pub cycle: u64,
    /// The fields of [`LIVE_FIELDS`], in order.
    pub values: [f64; LIVE_FIELDS.len()],
}

impl LiveView {
    /// The view of ground truth `g` with its cycle's command `c` and statistics `l`;
    /// `eps` is the plant's backlash half-width (NaN if unknown).
    pub fn of(
        g: &GroundTruth,
        c: Option<&ActuatorCommand>,
        l: Option<&LoopStats>,
        eps: f64,
    ) -> Self {
        let j = &g.joints[0];
        let nan = f64::NAN;
        Self {
            cycle: g.cycle,
            values: [
                g.time,
                j.theta_m - j.theta_l,
                eps,
                -eps,
                j.omega_l,
                j.omega_model,
                c.map_or(nan, |c| c.torque_ref[0]),
                j.torque_motor,
                l.map_or(nan, |l| l.lateness_ns as f64 / 1e3),
                l.map_or(nan, |l| l.compute_ns as f64 / 1e3),
            ],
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
        let v = LiveView::of(&g, None, None, 0.006);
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
        for (id, cfg) in panels.iter().filter(|(id, _)| id.starts_with("Plot!")) {
            for p in cfg["paths"].as_array().unwrap() {
                let v = p["value"].as_str().unwrap();
                let field = v
                    .strip_prefix(&format!("{LIVE_TOPIC}."))
                    .unwrap_or_else(|| panic!("{id}: {v}"));
                assert!(LIVE_FIELDS.contains(&field), "{id}: no field {field}");
                plotted += 1;
            }
        }
        assert_eq!(plotted, 9);
        assert_eq!(panels["Log!events"]["topicToRender"], LOG_TOPIC);
        assert!(panels.keys().any(|k| k.starts_with("Parameters!")));
    }
}
