//! Lockstep pacing on a recorder: the loop waits while a recorder lags too far behind, so a
//! recording stays complete at any speed; a recorder that stops progressing for 2 s is taken
//! as dead and the loop goes on without it. Real time never waits here.

use crate::clock;
use crate::config::Mode;
use crate::sample::RecorderProgress;
use crate::stats::SchedulerSummary;
use crate::transport::{Ipc, Names, pubsub, subscriber};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use std::time::Duration;

use super::SchedulerError;

/// Lockstep waits for a recorder that falls this far behind, so the recording stays complete
/// at any speed (well inside the subscriber queue depth).
const PACE_LAG: u64 = (crate::transport::SUBSCRIBER_BUFFER / 4) as u64;

/// Lockstep pacing on a recorder's progress.
pub(super) struct Pace {
    svc: PortFactory<Ipc, RecorderProgress, ()>,
    progress: Subscriber<Ipc, RecorderProgress, ()>,
    recorded: Option<u64>,
    alive: bool,
}

impl Pace {
    pub(super) fn open(
        node: &iceoryx2::node::Node<Ipc>,
        names: &Names,
    ) -> Result<Self, SchedulerError> {
        let name = names.service("recorder_progress");
        Ok(Self {
            svc: pubsub::<RecorderProgress>(node, &name)?,
            progress: subscriber::<RecorderProgress>(node, &name)?,
            recorded: None,
            alive: true,
        })
    }

    /// Before the cycle after `last`: in lockstep, waits while the recorder lags too far.
    /// Without a recorder (no publisher on its progress service: one relaxed load of a
    /// counter in shared memory) nothing is polled.
    #[inline]
    pub(super) fn wait(&mut self, mode: Mode, last: Option<u64>, summary: &mut SchedulerSummary) {
        if self.recorded.is_none() && self.svc.dynamic_config().number_of_publishers() == 0 {
            return;
        }
        while let Ok(Some(p)) = self.progress.receive() {
            self.recorded = Some(p.cycles_recorded);
        }
        let (Mode::Lockstep, Some(mut r), true, Some(l)) = (mode, self.recorded, self.alive, last)
        else {
            return;
        };
        if l < r + PACE_LAG {
            return;
        }
        // A recorder that stops progressing for 2 s is taken as dead and the loop goes on
        // without it. Lockstep only: sleeping here is the one wait outside the transport, and
        // real-time mode never reaches it.
        let since = clock::now_ns();
        while l + 1 > r + PACE_LAG {
            std::thread::sleep(Duration::from_micros(50));
            while let Ok(Some(p)) = self.progress.receive() {
                r = p.cycles_recorded;
            }
            if clock::now_ns() - since > 2_000_000_000 {
                self.alive = false;
                summary.recorder_lost = true;
                break;
            }
        }
        self.recorded = Some(r);
        summary.recorder_waits += 1;
    }
}
