//! `backdrive live`: serve a running bench to Foxglove (see [`crate::live`]).

use crate::exit;
use crate::live::control::eps_array;
use crate::live::{DEFAULT_ADDR, DEFAULT_RATE_HZ, LiveOptions, serve};
use std::net::SocketAddr;
use std::path::PathBuf;

/// Arguments of `backdrive live`.
#[derive(Debug, clap::Args)]
pub struct LiveArgs {
    /// Instance of the running bench (printed by `backdrive run`).
    #[arg(long, env = "BACKDRIVE_INSTANCE")]
    pub instance: String,
    /// Address of the WebSocket server Foxglove connects to (port 0: any free port; the
    /// address is printed as `live: ws://<addr>`).
    #[arg(long, default_value = DEFAULT_ADDR)]
    pub addr: SocketAddr,
    /// Rate of the sensor, command, truth, loop-statistics and derived channels [Hz]
    /// (events are sent every one; 0.01 to 1000).
    #[arg(long, default_value_t = DEFAULT_RATE_HZ)]
    pub rate: f64,
    /// The bench's experiment file (RON or JSON), for the backlash ±ε lines of `/backdrive/live`
    /// (default: each axis' ε from the bench's status).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Runs `backdrive live` until SIGINT/SIGTERM.
pub fn run(a: LiveArgs) -> anyhow::Result<i32> {
    let eps = match &a.config {
        Some(c) => Some(eps_array(&backdrive_plant_sim::load_experiment(c)?.driver)),
        None => None,
    };
    serve(&LiveOptions {
        instance: a.instance,
        addr: a.addr,
        rate_hz: a.rate,
        eps,
    })?;
    Ok(exit::OK)
}
