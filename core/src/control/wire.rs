//! The control service on the wire: fixed-size JSON messages over iceoryx2 request-response,
//! the client the command line uses and the server end of the scheduler's control thread.

use super::protocol::{Answer, Request};
use crate::transport::{Ipc, TransportError, node};
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Bytes of JSON one control message can carry.
pub const CONTROL_MSG_BYTES: usize = 16 * 1024;

/// Fixed-size control message (request or response): `len` bytes of UTF-8 JSON.
#[repr(C)]
#[derive(Clone, Copy, ZeroCopySend)]
pub struct ControlMsg {
    /// Bytes used.
    pub len: u32,
    /// JSON text.
    pub data: [u8; CONTROL_MSG_BYTES],
}

impl std::fmt::Debug for ControlMsg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ControlMsg({})", self.text())
    }
}

impl ControlMsg {
    /// A message holding `text` (refused if longer than [`CONTROL_MSG_BYTES`]).
    pub fn new(text: &str) -> Result<Self, ControlError> {
        if text.len() > CONTROL_MSG_BYTES {
            return Err(ControlError::TooLarge(text.len()));
        }
        let mut m = ControlMsg {
            len: text.len() as u32,
            data: [0; CONTROL_MSG_BYTES],
        };
        m.data[..text.len()].copy_from_slice(text.as_bytes());
        Ok(m)
    }

    /// The text.
    pub fn text(&self) -> String {
        let n = (self.len as usize).min(CONTROL_MSG_BYTES);
        String::from_utf8_lossy(&self.data[..n]).into_owned()
    }
}

/// Errors of the control client.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// Transport problem.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// No scheduler serves this instance.
    #[error(
        "no scheduler is serving instance `{instance}` (service `{service}` does not exist); is `backdrive run` running with that instance?"
    )]
    NoScheduler {
        /// Instance.
        instance: String,
        /// Service.
        service: String,
    },
    /// The service exists but no scheduler serves it yet (or any longer).
    #[error(
        "no scheduler is serving instance `{instance}` yet (service `{service}` has no server: its scheduler is starting, or gone)"
    )]
    NotServing {
        /// Instance.
        instance: String,
        /// Service.
        service: String,
    },
    /// No answer in time.
    #[error("scheduler of instance `{instance}` did not answer within {timeout_s:.1} s")]
    Timeout {
        /// Instance.
        instance: String,
        /// Timeout [s].
        timeout_s: f64,
    },
    /// Message too large.
    #[error("request of {0} bytes exceeds the {CONTROL_MSG_BYTES}-byte control message")]
    TooLarge(usize),
    /// The answer was not JSON.
    #[error("bad answer from scheduler: {0}")]
    BadAnswer(String),
}

/// Name of the control service of `instance`.
pub fn control_service(instance: &str) -> String {
    crate::transport::Names::new(instance).service("control")
}

type Rr = iceoryx2::service::port_factory::request_response::PortFactory<
    Ipc,
    ControlMsg,
    (),
    ControlMsg,
    (),
>;

fn rr_service(node: &Node<Ipc>, name: &str, create: bool) -> Result<Option<Rr>, TransportError> {
    let sn = ServiceName::new(name).map_err(|e| TransportError::Name {
        name: name.to_string(),
        message: format!("{e:?}"),
    })?;
    let b = node
        .service_builder(&sn)
        .request_response::<ControlMsg, ControlMsg>()
        .max_clients(16)
        .max_active_requests_per_client(4)
        .enable_safe_overflow_for_requests(true)
        .enable_safe_overflow_for_responses(true);
    let r = if create {
        b.open_or_create().map(Some).map_err(|e| format!("{e:?}"))
    } else {
        match b.open() {
            Ok(s) => Ok(Some(s)),
            Err(iceoryx2::service::builder::request_response::RequestResponseOpenError::DoesNotExist) => Ok(None),
            Err(e) => Err(format!("{e:?}")),
        }
    };
    r.map_err(|message| TransportError::Service {
        service: name.to_string(),
        message,
    })
}

/// A connection to the control service of one instance.
pub struct ControlClient {
    instance: String,
    _node: Node<Ipc>,
    service: Rr,
    client: iceoryx2::port::client::Client<Ipc, ControlMsg, (), ControlMsg, ()>,
}

impl ControlClient {
    /// Connects to the scheduler serving `instance`.
    pub fn connect(instance: &str) -> Result<Self, ControlError> {
        static N: AtomicU64 = AtomicU64::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let node = node(&format!("backdrive-client-{}-{n}", std::process::id()))?;
        let name = control_service(instance);
        let svc = rr_service(&node, &name, false)?.ok_or_else(|| ControlError::NoScheduler {
            instance: instance.to_string(),
            service: name.clone(),
        })?;
        let client = svc
            .client_builder()
            .create()
            .map_err(|e| TransportError::Service {
                service: name.clone(),
                message: format!("{e:?}"),
            })?;
        Ok(Self {
            instance: instance.to_string(),
            _node: node,
            service: svc,
            client,
        })
    }

    /// Sends `req` and waits up to `timeout` for the answer.
    pub fn call(&self, req: &Request, timeout: Duration) -> Result<Answer, ControlError> {
        // The scheduler creates the service, then its server: a request sent in between reaches
        // no server and would wait out the whole timeout (seen by tests that asked right after
        // start-up). A server present now gets the request (sending connects to it).
        if self.service.dynamic_config().number_of_servers() == 0 {
            return Err(ControlError::NotServing {
                instance: self.instance.clone(),
                service: control_service(&self.instance),
            });
        }
        let text =
            serde_json::to_string(req).map_err(|e| ControlError::BadAnswer(e.to_string()))?;
        let msg = ControlMsg::new(&text)?;
        let pending = self
            .client
            .send_copy(msg)
            .map_err(|e| TransportError::Service {
                service: control_service(&self.instance),
                message: format!("send failed: {e:?}"),
            })?;
        let start = Instant::now();
        loop {
            if let Ok(Some(r)) = pending.receive() {
                let t = r.payload().text();
                return Answer::from_json(&t)
                    .map_err(|e| ControlError::BadAnswer(format!("{e}: {t}")));
            }
            if start.elapsed() > timeout {
                return Err(ControlError::Timeout {
                    instance: self.instance.clone(),
                    timeout_s: timeout.as_secs_f64(),
                });
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    }
}

/// The server end, owned by the scheduler's control thread.
pub struct ControlServer {
    server: iceoryx2::port::server::Server<Ipc, ControlMsg, (), ControlMsg, ()>,
}

/// A received request waiting for its answer.
pub type ActiveRequest =
    iceoryx2::active_request::ActiveRequest<Ipc, ControlMsg, (), ControlMsg, ()>;

impl ControlServer {
    /// Creates the control service of `instance` on `node`.
    pub fn create(node: &Node<Ipc>, instance: &str) -> Result<Self, TransportError> {
        let name = control_service(instance);
        let svc = rr_service(node, &name, true)?.expect("created");
        let server = svc
            .server_builder()
            .create()
            .map_err(|e| TransportError::Service {
                service: name.clone(),
                message: format!("{e:?}"),
            })?;
        Ok(Self { server })
    }

    /// The next request, if any, with its parsed body.
    pub fn receive(&self) -> Option<(ActiveRequest, Result<Request, String>)> {
        let r = self.server.receive().ok().flatten()?;
        let text = r.payload().text();
        let req = serde_json::from_str(&text).map_err(|e| format!("bad request `{text}`: {e}"));
        Some((r, req))
    }
}

/// Answers `req` with `answer` (a refusal if it does not fit one message).
pub fn respond(req: ActiveRequest, answer: &Answer) {
    let mut text = answer.to_json();
    if text.len() > CONTROL_MSG_BYTES {
        text = Answer::refused(format!(
            "answer of {} bytes exceeds the {CONTROL_MSG_BYTES}-byte control message",
            text.len()
        ))
        .to_json();
    }
    if let Ok(m) = ControlMsg::new(&text) {
        let _ = req.send_copy(m);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unique(tag: &str) -> String {
        static N: AtomicU64 = AtomicU64::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        format!("wire-{tag}-{}-{n}", std::process::id())
    }

    #[test]
    fn a_request_before_the_server_exists_is_refused_at_once_and_one_after_is_answered() {
        let inst = unique("early");
        let node = node(&format!("backdrive-test-{inst}")).unwrap();
        // What a starting scheduler has between creating the service and its server.
        let _svc = rr_service(&node, &control_service(&inst), true).unwrap();
        let client = ControlClient::connect(&inst).unwrap();
        let t = Instant::now();
        let early = client.call(&Request::Status, Duration::from_secs(5));
        assert!(
            matches!(early, Err(ControlError::NotServing { .. })),
            "{early:?}"
        );
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "it waited the timeout out"
        );
        // Ports are not `Send`: the server lives on its thread, with its own node.
        let (ready_tx, ready) = std::sync::mpsc::channel();
        let i = inst.clone();
        let answering = std::thread::spawn(move || {
            let node = crate::transport::node(&format!("backdrive-test-server-{i}")).unwrap();
            let server = ControlServer::create(&node, &i).unwrap();
            ready_tx.send(()).unwrap();
            let t = Instant::now();
            while t.elapsed() < Duration::from_secs(30) {
                if let Some((req, body)) = server.receive() {
                    assert!(matches!(body, Ok(Request::Status)), "{body:?}");
                    respond(req, &Answer::refused("test answer"));
                    return;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            panic!("no request reached the server");
        });
        ready.recv().unwrap();
        let late = client.call(&Request::Status, Duration::from_secs(30));
        answering.join().unwrap();
        assert!(matches!(late, Ok(Answer::Refused(_))), "{late:?}");
    }
}
