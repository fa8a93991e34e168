//! One module per `backdrive` subcommand (the control commands `status`, `list`, `switch` and
//! `set` are in the crate root).

pub mod backlash_id;
pub mod bench;
pub mod compare;
pub mod design;
pub mod export;
pub mod freqresp;
pub mod info;
pub mod install;
pub mod monitor;
pub mod replay;
pub mod run;
