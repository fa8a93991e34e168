//! The command-line definitions (clap) of `backdrive` and `backdrive-recorder`; the commands
//! themselves live in [`crate::cmd`].

use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// backdrive: a shared-memory real-time control middleware with plug-in controllers.
#[derive(Debug, Parser)]
#[command(name = "backdrive", version, about)]
pub struct Cli {
    /// More output: -v adds the child processes' stderr (each line under its process's
    /// name) with levels and times, -vv everything. `RUST_LOG` overrides both.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    /// Only warnings and errors (and the result).
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    pub quiet: bool,
    /// What to do.
    #[command(subcommand)]
    pub command: Cmd,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Cmd {
    /// Run one experiment: start the plant simulator and the scheduler, print a summary.
    Run(RunArgs),
    /// Show a running bench: active controller (and every task of a controller graph: plug-in,
    /// parameters, rate, signals), loop rate, cycles, lateness, faults.
    Status {
        /// Instance of the running bench (printed by `backdrive run`).
        #[arg(long, env = "BACKDRIVE_INSTANCE")]
        instance: String,
        /// Print the answer as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Watch a running bench in the terminal: controller and parameters, loop rate,
    /// lateness, misses, faults, Δθ against ±ε, ω_L and the events (q, Esc or Ctrl-C quits).
    Monitor(crate::cmd::monitor::MonitorArgs),
    /// List loaded (every task of a controller graph, named) and available controller plug-ins
    /// of a running bench.
    List {
        /// Instance of the running bench.
        #[arg(long, env = "BACKDRIVE_INSTANCE")]
        instance: String,
        /// Print the answer as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Swap the controller of a running bench (bumplessly, at a cycle boundary).
    Switch {
        /// Plug-in name or path (or take it from --config).
        plugin: Option<String>,
        /// Parameters as RON, e.g. --params "(k_p: 31.2, k_d: 0.243, derivative_cutoff_hz: 1000.0)"
        #[arg(long)]
        params: Option<String>,
        /// Take plug-in and parameters from this experiment file's `controller` section.
        #[arg(long)]
        config: Option<PathBuf>,
        /// The task of the controller graph to swap (default: the single task).
        #[arg(long)]
        task: Option<String>,
        /// Instance of the running bench.
        #[arg(long, env = "BACKDRIVE_INSTANCE")]
        instance: String,
        /// Print the answer as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Change parameters of the active controller of a running bench: name=value...
    Set {
        /// Assignments, e.g. k_p=40 k_d=0.3
        #[arg(required = true)]
        assignments: Vec<String>,
        /// The task of the controller graph to change (default: the single task).
        #[arg(long)]
        task: Option<String>,
        /// Instance of the running bench.
        #[arg(long, env = "BACKDRIVE_INSTANCE")]
        instance: String,
        /// Print the answer as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Serve a running bench to Foxglove (WebSocket, `foxglove.sdk.v1`): its channels at a
    /// chosen rate, the active controller's parameters, and a `switch` service.
    Live(crate::cmd::live::LiveArgs),
    /// Describe a recording: channels, counts, duration, cycle range, gaps, embedded config.
    Info {
        /// The MCAP file.
        file: PathBuf,
        /// Print as JSON.
        #[arg(long)]
        json: bool,
        /// Read every message and check every chunk's CRC instead of answering from the summary.
        #[arg(long)]
        verify: bool,
    },
    /// Export a recording as the per-cycle trace CSV: the columns of `run --trace` plus `d_hat,omega_l_ref` (NaN where the controller has none).
    Export {
        /// The MCAP file.
        file: PathBuf,
        /// Output CSV.
        #[arg(long)]
        csv: PathBuf,
        /// Also write a controller graph's recorded signals to this CSV (`cycle,t,<signal>…`).
        #[arg(long)]
        signals: Option<PathBuf>,
    },
    /// Replay a recording's sensor samples against a controller and compare the commands.
    Replay {
        /// The MCAP file.
        file: PathBuf,
        /// Controller plug-in to replay against (default: the recorded one, with its changes).
        #[arg(long)]
        controller: Option<String>,
        /// Its parameters (RON); with --controller, or alone to change the recorded one's.
        #[arg(long)]
        params: Option<String>,
        /// Take the controller from this experiment file.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Record the replay as a new MCAP file.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// (internal) Replay driver process.
    #[command(hide = true)]
    ReplayDriver {
        /// Resolved experiment (JSON).
        #[arg(long)]
        config: PathBuf,
        /// Recording.
        #[arg(long)]
        recording: PathBuf,
        /// Instance.
        #[arg(long)]
        instance: String,
        /// Where to write the received commands.
        #[arg(long)]
        commands_out: PathBuf,
    },
    /// Run several experiments and write the paper's figures, metrics and traces into a folder.
    Compare {
        /// Experiment configs (RON); each becomes one method named after its file.
        #[arg(required = true)]
        configs: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Override a field in every config, e.g. --set rate_hz=1000
        #[arg(long = "set", value_name = "FIELD.PATH=VALUE")]
        set: Vec<String>,
        /// Runs at once (default: number of CPUs).
        #[arg(long)]
        jobs: Option<usize>,
    },
    /// Measure each claim against a baseline taken in the same run: loop vs raw iceoryx2,
    /// real time idle and under a CPU hog, plug-in ABI cost, plant cost, the paper's scenario
    /// end to end, swaps on a running loop, and the machine. Prints a table and writes
    /// `bench.json` and `bench.md`.
    Bench {
        /// Short runs: the whole bench within about a minute.
        #[arg(long)]
        quick: bool,
        /// Output folder for `bench.json` and `bench.md`.
        #[arg(long, default_value = crate::cmd::bench::DEFAULT_OUT)]
        out: PathBuf,
        /// Scenario to measure instead of the embedded paper scenario (configs/paper/proposed.ron).
        #[arg(long)]
        scenario: Option<PathBuf>,
    },
    /// Print a shell completion script, e.g. `backdrive completions bash > ~/.local/share/bash-completion/completions/backdrive`.
    Completions {
        /// The shell.
        shell: clap_complete::Shell,
    },
    /// Print the man page (roff), e.g. `backdrive man > backdrive.1`.
    Man,
    /// Install the binaries, plug-ins and example configs into a prefix (bin/,
    /// lib/backdrive/plugins/, share/backdrive/configs/) that runs from any directory.
    Install {
        /// Where to install, e.g. ~/.local or /usr/local.
        #[arg(long)]
        prefix: PathBuf,
        /// Take the example configs from here (default: the repository of this build).
        #[arg(long)]
        configs: Option<PathBuf>,
    },
    /// Identify the backlash: reverse the motor's velocity repeatedly through the real loop
    /// and read the width 2ε off the two encoders at each reversal (the paper's Fig. 6).
    BacklashId(BacklashIdArgs),
    /// Propose K' and K_d for the proposed method from the largest force and the backlash;
    /// the linearised loop's stability limits, margins and root loci.
    Design(crate::cmd::design::DesignArgs),
    /// (internal) One busy process of `backdrive bench`'s CPU hog.
    #[command(hide = true)]
    BenchHog,
    /// Identify the bench: frequency responses T_M* → θ_M, θ_L through the real loop and a
    /// two-inertia fit (the paper's Figs 4 and 5).
    Freqresp(crate::cmd::freqresp::FreqrespArgs),
    /// (internal) Echo side of `backdrive bench`.
    #[command(hide = true)]
    BenchPong {
        /// Instance.
        #[arg(long)]
        instance: String,
        /// Wait strategy as JSON.
        #[arg(long)]
        wait: String,
        /// Number of pings.
        #[arg(long)]
        count: u64,
        /// The services' settings: iceoryx2's defaults, or the loop's.
        #[arg(long, value_enum, default_value = "default")]
        qos: crate::cmd::bench::Qos,
    },
}

/// Arguments of `backdrive run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Experiment config (RON).
    pub config: PathBuf,
    /// Write one CSV row per control cycle here (`-`: to stdout, the summary then on stderr).
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Write everything into this folder: `<name>.csv` (trace with `d_hat,omega_l_ref`),
    /// `<name>.mcap` (recording), metrics and the figures (fig14/15/16, fig12 for observers).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Record every cycle (sensor, command, ground truth, loop statistics, events) to MCAP.
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Override a config field by its path, e.g. --set disturbance.step.amplitude=0.03
    #[arg(long = "set", value_name = "FIELD.PATH=VALUE")]
    pub set: Vec<String>,
    /// Override the mode.
    #[arg(long, value_parser = ["lockstep", "realtime"])]
    pub mode: Option<String>,
    /// Override the duration [s].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Instance name (service namespace); default from the config, else unique per run.
    #[arg(long)]
    pub instance: Option<String>,
    /// What drives the bench: the plant simulator, or the pass-through driver (each command
    /// echoed into the next sample, no physics: the middleware's own cost; no plant metrics).
    #[arg(long, value_parser = ["sim", "passthrough"], default_value = "sim")]
    pub driver: String,
    /// Serve the bench to Foxglove while it runs (`backdrive live` alongside) on this address
    /// (default 127.0.0.1:8765); import configs/foxglove/backdrive.layout.json there.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::live::DEFAULT_ADDR)]
    pub live: Option<std::net::SocketAddr>,
}

/// Arguments of `backdrive backlash-id`.
#[derive(Debug, clap::Args)]
pub struct BacklashIdArgs {
    /// Experiment config (RON) whose controller is the `reversal` plug-in, e.g.
    /// configs/ident/backlash.ron.
    pub config: PathBuf,
    /// Write the plot of one reversal (`backlash.png`, `.svg`) into this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print `{eps_rad, eps_spread_rad, reversals, joint}` as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Override a config field by its path, e.g. --set plant.backlash_eps=0.002
    #[arg(long = "set", value_name = "FIELD.PATH=VALUE")]
    pub set: Vec<String>,
    /// The joint (axis) whose encoders and reference are read, 0 to the joint count − 1.
    #[arg(long, default_value_t = 0)]
    pub joint: usize,
}

/// Arguments of the recorder process.
#[derive(Debug, Parser)]
#[command(
    name = "backdrive-recorder",
    about = "Records a bench's services to MCAP"
)]
pub struct RecorderArgs {
    /// Resolved experiment (JSON from the launcher, or RON).
    #[arg(long)]
    pub config: PathBuf,
    /// Instance to record.
    #[arg(long)]
    pub instance: String,
    /// Output file.
    #[arg(long)]
    pub out: PathBuf,
}
