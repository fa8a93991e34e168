//! The recorded messages that have strings or sequences — control events and
//! `sensor_msgs/msg/JointState` — and their CDR encoding through the `cdr-encoding` crate.
//!
//! `cdr-encoding` is RustDDS's serde CDR implementation (Atostek, maintained with RustDDS):
//! serde-derived types, CDR alignment rules, strings with their length and NUL, sequences
//! with their count. The fixed-layout project messages do not need it: their `#[repr(C)]`
//! bytes already are their CDR body (see [`super::schema`]; a test here checks that against
//! this crate's output).

use super::schema::CDR_LE;
use backdrive_core::control::{ControlEvent, EventKind};
use backdrive_core::sample::GroundTruth;
use byteorder::LittleEndian;
use serde::{Deserialize, Serialize};

/// `backdrive_msgs/msg/ControlEvent`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventMsg {
    /// Cycle at which it took effect (or was refused).
    pub cycle: u64,
    /// The kind's number ([`EventKind`]).
    pub kind_code: u32,
    /// The kind's name (`switch`, `set`, `refused`, `fault`, or `unknown`).
    pub kind: String,
    /// The plug-in it concerns (`""` when the event names none).
    pub plugin: String,
    /// The detail object as JSON text (parameters, reason, error).
    pub detail: String,
}

impl EventMsg {
    /// The message of a shared-memory event. An unknown kind (a newer scheduler) is kept as
    /// `unknown` rather than dropped.
    pub fn of(e: &ControlEvent) -> Self {
        let detail = e.detail_text();
        let plugin = serde_json::from_str::<serde_json::Value>(&detail)
            .ok()
            .and_then(|v| v["plugin"].as_str().map(str::to_owned))
            .unwrap_or_default();
        Self {
            cycle: e.cycle,
            kind_code: e.kind,
            kind: EventKind::try_from(e.kind)
                .map_or("unknown", EventKind::name)
                .into(),
            plugin,
            detail,
        }
    }

    /// The event as the JSON record replay and `info` read (`{"cycle", "kind", "detail"}`),
    /// the same shape as in recordings with a `json` events channel.
    pub fn to_record(&self) -> serde_json::Value {
        let detail: serde_json::Value = serde_json::from_str(&self.detail).unwrap_or_default();
        serde_json::json!({"cycle": self.cycle, "kind": self.kind, "detail": detail})
    }
}

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds since the Unix epoch.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// A time from nanoseconds since the Unix epoch (seconds saturate in 2038, as ROS 2's).
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// When the state was sampled.
    pub stamp: Time,
    /// Coordinate frame (none here).
    pub frame_id: String,
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Stamp and frame.
    pub header: Header,
    /// Joint names: `motor` and `load` for one drive; `motor_0`, `load_0`, `motor_1`, … for
    /// several.
    pub name: Vec<String>,
    /// Angles [rad].
    pub position: Vec<f64>,
    /// Angular velocities [rad/s].
    pub velocity: Vec<f64>,
    /// Torques [Nm]: the motor's torque, and the shaft torque acting on the load.
    pub effort: Vec<f64>,
}

impl JointState {
    /// The state of every drive of `g` (its true plant states), stamped `stamp_ns`.
    pub fn of_truth(g: &GroundTruth, stamp_ns: u64) -> Self {
        let n = (g.joint_count as usize).min(g.joints.len());
        let mut s = Self {
            header: Header {
                stamp: Time::from_ns(stamp_ns),
                frame_id: String::new(),
            },
            name: Vec::with_capacity(2 * n),
            position: Vec::with_capacity(2 * n),
            velocity: Vec::with_capacity(2 * n),
            effort: Vec::with_capacity(2 * n),
        };
        for (i, j) in g.joints[..n].iter().enumerate() {
            // One drive keeps the plain names; several are numbered from 0.
            let suffix = if n == 1 {
                String::new()
            } else {
                format!("_{i}")
            };
            s.name.push(format!("motor{suffix}"));
            s.name.push(format!("load{suffix}"));
            s.position.extend([j.theta_m, j.theta_l]);
            s.velocity.extend([j.omega_m, j.omega_l]);
            s.effort.extend([j.torque_motor, j.shaft_torque]);
        }
        s
    }
}

/// Why a CDR message could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// The body does not start with the little-endian CDR header.
    #[error("not little-endian CDR (header {0:02x?})")]
    Header(Vec<u8>),
    /// The serialiser refused the value or the body does not fit the type.
    #[error("CDR: {0}")]
    Codec(#[from] cdr_encoding::Error),
}

/// Appends the CDR header and `v`'s CDR body to `out`.
pub fn encode<T: Serialize>(v: &T, out: &mut Vec<u8>) -> Result<(), CdrError> {
    out.extend_from_slice(&CDR_LE);
    cdr_encoding::to_writer::<T, LittleEndian, _>(&mut *out, v)?;
    Ok(())
}

/// Decodes a message with its CDR header.
pub fn decode<'de, T: Deserialize<'de>>(data: &'de [u8]) -> Result<T, CdrError> {
    match data.get(..4) {
        Some(h) if h == CDR_LE => {}
        h => return Err(CdrError::Header(h.unwrap_or(data).to_vec())),
    }
    Ok(cdr_encoding::from_bytes::<T, LittleEndian>(&data[4..])?.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recording::schema::bytes_of;
    use backdrive_core::sample::{LoopStats, SensorSample};

    #[test]
    fn an_event_round_trips_and_names_its_plugin() {
        let e = ControlEvent::new(
            12,
            EventKind::Set as u32,
            r#"{"plugin":"pd","params":{"k_p":2.0}}"#,
        );
        let m = EventMsg::of(&e);
        assert_eq!(
            (m.kind.as_str(), m.plugin.as_str(), m.kind_code),
            ("set", "pd", 2)
        );
        let mut b = Vec::new();
        encode(&m, &mut b).unwrap();
        let back: EventMsg = decode(&b).unwrap();
        assert_eq!(back, m);
        let r = back.to_record();
        assert_eq!(r["cycle"], 12);
        assert_eq!(r["detail"]["params"]["k_p"], 2.0);
    }

    #[test]
    fn the_cdr_of_an_event_is_laid_out_as_the_spec_says() {
        let m = EventMsg {
            cycle: 1,
            kind_code: 3,
            kind: "ab".into(),
            plugin: String::new(),
            detail: "{}".into(),
        };
        let mut b = Vec::new();
        encode(&m, &mut b).unwrap();
        let mut want = CDR_LE.to_vec();
        want.extend(1u64.to_le_bytes());
        want.extend(3u32.to_le_bytes());
        want.extend(3u32.to_le_bytes()); // "ab" with its NUL
        want.extend(b"ab\0\0"); // then padding to the next u32
        want.extend(1u32.to_le_bytes()); // "" is its NUL alone
        want.extend(b"\0\0\0\0");
        want.extend(3u32.to_le_bytes());
        want.extend(b"{}\0");
        assert_eq!(b, want);
    }

    #[test]
    fn joint_states_name_both_sides_of_each_drive() {
        let mut g = GroundTruth {
            joint_count: 1,
            ..Default::default()
        };
        g.joints[0].theta_m = 0.5;
        g.joints[0].omega_l = -2.0;
        g.joints[0].shaft_torque = 0.25;
        let s = JointState::of_truth(&g, 1_700_000_000_123_456_789);
        assert_eq!(s.name, ["motor", "load"]);
        assert_eq!(s.position, [0.5, 0.0]);
        assert_eq!(s.velocity, [0.0, -2.0]);
        assert_eq!(s.effort, [0.0, 0.25]);
        assert_eq!(
            s.header.stamp,
            Time {
                sec: 1_700_000_000,
                nanosec: 123_456_789
            }
        );
        let mut b = Vec::new();
        encode(&s, &mut b).unwrap();
        assert_eq!(decode::<JointState>(&b).unwrap(), s);
        g.joint_count = 3;
        g.joints[2].theta_l = 0.75;
        let s = JointState::of_truth(&g, 0);
        assert_eq!(
            s.name,
            [
                "motor_0", "load_0", "motor_1", "load_1", "motor_2", "load_2"
            ]
        );
        assert_eq!(s.position, [0.5, 0.0, 0.0, 0.0, 0.0, 0.75]);
    }

    #[test]
    fn the_fixed_payloads_bytes_are_what_a_cdr_serialiser_writes() {
        // The same fields, in schema order, through cdr-encoding: tuples and arrays are
        // written without length, as CDR does for structs and fixed arrays.
        let mut s = SensorSample {
            cycle: 9,
            time: 0.5,
            joint_count: 1,
            status: 4,
            ..Default::default()
        };
        s.joints[0].motor_angle = 1.25;
        s.joints[3].force = -3.0;
        let joints: Vec<(f64, f64, f64, f64)> = s
            .joints
            .iter()
            .map(|j| (j.motor_angle, j.load_angle, j.motor_torque, j.force))
            .collect();
        let mirror = (
            s.cycle,
            s.time,
            s.joint_count,
            s.status,
            [joints[0], joints[1], joints[2], joints[3]],
        );
        let cdr = cdr_encoding::to_vec::<_, LittleEndian>(&mirror).unwrap();
        assert_eq!(cdr, bytes_of(&s));
        let l = LoopStats {
            cycle: 3,
            t_start_ns: 4,
            compute_ns: 5,
            lateness_ns: 6,
            flags: 7,
            skipped: 8,
        };
        let mirror = (3u64, 4u64, 5u64, 6u64, 7u32, 8u32);
        let cdr = cdr_encoding::to_vec::<_, LittleEndian>(&mirror).unwrap();
        assert_eq!(cdr, bytes_of(&l));
    }

    #[test]
    fn a_body_without_the_cdr_header_is_refused() {
        assert!(matches!(
            decode::<EventMsg>(b"{}"),
            Err(CdrError::Header(_))
        ));
        assert!(matches!(
            decode::<EventMsg>(&[0, 1, 0, 0, 1]),
            Err(CdrError::Codec(_))
        ));
    }
}
