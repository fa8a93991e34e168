//! Link setting of `backdrive-bench-static` (and its benchmarks).
//!
//! This crate links the shipped controller crates statically (as rlibs) to measure the
//! plug-in ABI against a direct call. Each of them also exports the plug-in entry symbol
//! `backdrive_plugin_entry` (for its own cdylib), so the five definitions meet in one
//! executable. The executable never calls that symbol (plug-ins are loaded from their `.so`),
//! so any one of the identical-purpose definitions may stand: tell the linker so.

fn main() {
    println!("cargo:rustc-link-arg=-Wl,--allow-multiple-definition");
}
