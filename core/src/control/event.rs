//! Control events: every applied or refused change and every fault, as published on
//! `backdrive/<instance>/events` and as recorded.
//!
//! [`ControlEvent`] is the fixed shared-memory message; its layout and kind numbers are what
//! existing recordings contain, so they do not change. [`Event`] is the typed content, and
//! [`EventRecord`] its JSON form in a recording: `{"cycle", "kind", "detail"}`.

use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};

/// Bytes of JSON detail one [`ControlEvent`] carries.
pub const EVENT_DETAIL_BYTES: usize = 1024;

/// Kinds of [`ControlEvent`]; the numbers are on the wire and in recordings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u32)]
pub enum EventKind {
    /// A controller swap took effect.
    Switch = 1,
    /// A parameter change took effect.
    Set = 2,
    /// A change was refused.
    Refused = 3,
    /// The active controller faulted.
    Fault = 4,
}

impl EventKind {
    /// Every kind, in number order.
    pub const ALL: [EventKind; 4] = [Self::Switch, Self::Set, Self::Refused, Self::Fault];

    /// The name used in recordings ("switch", "set", "refused", "fault").
    pub fn name(self) -> &'static str {
        match self {
            Self::Switch => "switch",
            Self::Set => "set",
            Self::Refused => "refused",
            Self::Fault => "fault",
        }
    }
}

/// A kind number no [`EventKind`] has.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("unknown control event kind {0}")]
pub struct UnknownEventKind(pub u32);

impl TryFrom<u32> for EventKind {
    type Error = UnknownEventKind;
    fn try_from(n: u32) -> Result<Self, Self::Error> {
        Self::ALL
            .into_iter()
            .find(|k| *k as u32 == n)
            .ok_or(UnknownEventKind(n))
    }
}

/// What happened, with its detail.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", content = "detail", rename_all = "snake_case")]
pub enum Event {
    /// A controller swap took effect.
    Switch {
        /// New controller.
        plugin: String,
        /// Its parameters.
        params: serde_json::Value,
        /// The graph task swapped; absent: the whole controller (recordings before per-task
        /// changes have none).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        task: Option<String>,
    },
    /// A parameter change took effect.
    Set {
        /// The controller changed.
        plugin: String,
        /// Its full parameters after the change.
        params: serde_json::Value,
        /// The graph task changed; absent: the whole controller.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        task: Option<String>,
    },
    /// A change was refused.
    Refused {
        /// Why.
        reason: String,
    },
    /// The active controller faulted.
    Fault {
        /// Error or panic message, naming the controller.
        error: String,
        /// Whether the configured fallback took over (else zero torque).
        fallback: bool,
    },
}

impl Event {
    /// Its kind.
    pub fn kind(&self) -> EventKind {
        match self {
            Event::Switch { .. } => EventKind::Switch,
            Event::Set { .. } => EventKind::Set,
            Event::Refused { .. } => EventKind::Refused,
            Event::Fault { .. } => EventKind::Fault,
        }
    }
}

/// An event with its cycle: the JSON line a recording stores.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    /// Cycle at which it took effect (or was refused).
    pub cycle: u64,
    /// What happened.
    #[serde(flatten)]
    pub event: Event,
}

/// Why a [`ControlEvent`] could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum EventError {
    /// Its kind number is unknown.
    #[error(transparent)]
    Kind(#[from] UnknownEventKind),
    /// Its detail does not fit its kind.
    #[error("control event of cycle {cycle} ({kind}): bad detail `{detail}`: {source}")]
    Detail {
        /// Cycle.
        cycle: u64,
        /// Kind name.
        kind: &'static str,
        /// The detail text.
        detail: String,
        /// Parser error.
        source: serde_json::Error,
    },
}

/// One swap, parameter change, refusal or fault, published on `backdrive/<instance>/events`.
#[repr(C)]
#[derive(Clone, Copy, ZeroCopySend)]
pub struct ControlEvent {
    /// Cycle at which it took effect (or was refused).
    pub cycle: u64,
    /// [`EventKind`] as a number.
    pub kind: u32,
    /// Bytes used in `detail`.
    pub len: u32,
    /// JSON: plug-in, parameters, reason.
    pub detail: [u8; EVENT_DETAIL_BYTES],
}

impl std::fmt::Debug for ControlEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "ControlEvent(cycle {}, kind {}, {})",
            self.cycle,
            self.kind,
            self.detail_text()
        )
    }
}

impl ControlEvent {
    /// An event with `detail` (truncated to [`EVENT_DETAIL_BYTES`] at a character boundary).
    pub fn new(cycle: u64, kind: u32, detail: &str) -> Self {
        let mut d = [0u8; EVENT_DETAIL_BYTES];
        let mut n = detail.len().min(EVENT_DETAIL_BYTES);
        while !detail.is_char_boundary(n) {
            n -= 1;
        }
        d[..n].copy_from_slice(&detail.as_bytes()[..n]);
        Self {
            cycle,
            kind,
            len: n as u32,
            detail: d,
        }
    }

    /// The message for `event` at `cycle`.
    pub fn of(cycle: u64, event: &Event) -> Self {
        let v = serde_json::to_value(event).unwrap_or_default();
        Self::new(cycle, event.kind() as u32, &v["detail"].to_string())
    }

    /// The detail text.
    pub fn detail_text(&self) -> String {
        String::from_utf8_lossy(&self.detail[..(self.len as usize).min(EVENT_DETAIL_BYTES)])
            .into_owned()
    }

    /// The typed event (fails on an unknown kind or a detail that does not fit it, e.g. one
    /// truncated at [`EVENT_DETAIL_BYTES`]).
    pub fn decode(&self) -> Result<EventRecord, EventError> {
        let kind = EventKind::try_from(self.kind)?;
        let text = self.detail_text();
        let bad = |source| EventError::Detail {
            cycle: self.cycle,
            kind: kind.name(),
            detail: text.clone(),
            source,
        };
        let detail: serde_json::Value = serde_json::from_str(&text).map_err(bad)?;
        let v = serde_json::json!({"cycle": self.cycle, "kind": kind.name(), "detail": detail});
        serde_json::from_value(v).map_err(bad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn kind_numbers_are_those_in_recordings() {
        let expect = [(1, "switch"), (2, "set"), (3, "refused"), (4, "fault")];
        for (k, (n, name)) in EventKind::ALL.into_iter().zip(expect) {
            assert_eq!(k as u32, n);
            assert_eq!(EventKind::try_from(n), Ok(k));
            assert_eq!(k.name(), name);
            assert_eq!(serde_json::to_value(k).unwrap(), json!(name));
        }
        assert_eq!(EventKind::try_from(0), Err(UnknownEventKind(0)));
        assert_eq!(EventKind::try_from(5), Err(UnknownEventKind(5)));
    }

    #[test]
    fn events_round_trip_through_the_shared_memory_message() {
        let events = [
            Event::Switch {
                plugin: "pd".into(),
                params: json!({"k_p": 1.0}),
                task: None,
            },
            Event::Set {
                plugin: "pd".into(),
                params: json!({"k_p": 2.0, "k_d": 0.5}),
                task: None,
            },
            Event::Switch {
                plugin: "dob".into(),
                params: json!({}),
                task: Some("observer".into()),
            },
            Event::Set {
                plugin: "impedance_law".into(),
                params: json!({"k_p": 4.0}),
                task: Some("law".into()),
            },
            Event::Refused {
                reason: "no active controller".into(),
            },
            Event::Fault {
                error: "panic in controller 'x': boom".into(),
                fallback: true,
            },
        ];
        for (i, event) in events.into_iter().enumerate() {
            let m = ControlEvent::of(i as u64 * 10, &event);
            assert_eq!(m.kind, event.kind() as u32);
            let rec = m.decode().unwrap();
            assert_eq!(rec.cycle, i as u64 * 10);
            assert_eq!(rec.event, event);
        }
    }

    #[test]
    fn the_recorded_json_line_keeps_its_shape() {
        let rec = EventRecord {
            cycle: 7,
            event: Event::Fault {
                error: "e".into(),
                fallback: false,
            },
        };
        let v = serde_json::to_value(&rec).unwrap();
        assert_eq!(
            v,
            json!({"cycle": 7, "kind": "fault", "detail": {"error": "e", "fallback": false}})
        );
        assert_eq!(serde_json::from_value::<EventRecord>(v).unwrap(), rec);
        // The detail of the untyped protocol decodes as well.
        let old = ControlEvent::new(3, 1, r#"{"plugin":"pd","params":{"k_p":1.0}}"#);
        assert_eq!(old.decode().unwrap().event.kind(), EventKind::Switch);
    }

    #[test]
    fn a_task_is_named_only_when_there_is_one_and_old_lines_mean_the_whole_controller() {
        let whole = Event::Set {
            plugin: "pd".into(),
            params: json!({"k_p": 1.0}),
            task: None,
        };
        let v = serde_json::to_value(&whole).unwrap();
        assert_eq!(v["detail"], json!({"plugin": "pd", "params": {"k_p": 1.0}}));
        let one = Event::Switch {
            plugin: "dob".into(),
            params: json!({}),
            task: Some("observer".into()),
        };
        let v = serde_json::to_value(&one).unwrap();
        assert_eq!(v["detail"]["task"], json!("observer"));
        // A line recorded before tasks were named: the whole controller.
        let old: EventRecord = serde_json::from_value(
            json!({"cycle": 5, "kind": "set", "detail": {"plugin": "pd", "params": {}}}),
        )
        .unwrap();
        assert!(matches!(old.event, Event::Set { task: None, .. }));
    }

    #[test]
    fn undecodable_events_name_what_is_wrong() {
        let e = ControlEvent::new(1, 9, "{}").decode().unwrap_err();
        assert!(e.to_string().contains("kind 9"), "{e}");
        let e = ControlEvent::new(2, 2, r#"{"reason":"x"}"#)
            .decode()
            .unwrap_err();
        assert!(e.to_string().contains("cycle 2 (set)"), "{e}");
        // Truncated at a character boundary, never in the middle of one.
        let long = "é".repeat(EVENT_DETAIL_BYTES);
        let m = ControlEvent::new(0, 3, &long);
        assert_eq!(m.len as usize, EVENT_DETAIL_BYTES);
        assert!(m.detail_text().chars().all(|c| c == 'é'));
    }
}
