//! The control interface of a running scheduler: the typed protocol, its transport, and the
//! events a scheduler publishes.
//!
//! A scheduler serves requests on the iceoryx2 request-response service
//! `backdrive/<instance>/control` from its control thread; the `backdrive` command line (or any
//! program using [`ControlClient`]) talks to it with [`Request`]s and reads typed [`Answer`]s:
//!
//! ```no_run
//! use backdrive_core::control::{Answer, ControlClient, Request};
//! use std::time::Duration;
//! let client = ControlClient::connect("demo")?;
//! let req = Request::Set { params: serde_json::json!({"k_p": 40.0}) };
//! match client.call(&req, Duration::from_secs(5))? {
//!     Answer::Done(d) => println!("active from cycle {}", d.active_cycle),
//!     Answer::Refused(r) => println!("refused: {}", r.error),
//!     other => println!("{other:?}"),
//! }
//! # Ok::<(), backdrive_core::control::ControlError>(())
//! ```
//!
//! Every applied or refused change and every fault is published as a [`ControlEvent`] on
//! `backdrive/<instance>/events`; [`ControlEvent::decode`] gives the typed [`Event`].

mod event;
mod protocol;
mod wire;

pub use event::{
    ControlEvent, EVENT_DETAIL_BYTES, Event, EventError, EventKind, EventRecord, UnknownEventKind,
};
pub use protocol::TaskStatus;
pub use protocol::{
    ActiveStatus, Answer, AvailablePlugin, ChangeDone, ChangeOp, ControllerState, FIXTURE_PREFIX,
    FallbackStatus, Listing, LoadedPlugin, Refusal, Request, Status,
};
pub use wire::{
    ActiveRequest, CONTROL_MSG_BYTES, ControlClient, ControlError, ControlMsg, ControlServer,
    control_service, respond,
};
