//! Lockstep traces of the paper's configs are bit-identical to the committed checksums, so a
//! refactor that changes any number of any cycle is caught. Lockstep results do not depend on
//! timing, so the checksums hold on any machine of the same architecture.
//!
//! They detect change, they do not prove correctness (they are the code's own output): the
//! physics of the same configs is checked independently elsewhere, against the paper and
//! closed-form models (`paper.rs`, `compare.rs`, the plant's convergence tests).
//!
//! The checksums are `sha256sum` of `backdrive run <config> --trace <file>`; after a change
//! that is meant to alter results, regenerate `tests/golden/lockstep-traces.sha256` with that
//! command and say why in the commit, with the evidence that the new traces agree with the old
//! ones where they should (`tests/golden/compare_traces.py <old dir> <new dir>`; the exact
//! plant integrator's is in `tests/golden/exact-integrator-evidence.md`).

use backdrive_e2e::*;
use sha2::{Digest, Sha256};

fn golden() -> Vec<(String, String)> {
    let path = repo().join("tests/golden/lockstep-traces.sha256");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let (hash, cfg) = l
                .split_once("  ")
                .unwrap_or_else(|| panic!("{}: bad line {l:?}", path.display()));
            (hash.to_string(), cfg.to_string())
        })
        .collect()
}

fn trace_hash(config_rel: &str, dir: &std::path::Path) -> String {
    let trace = dir.join("trace.csv");
    let cfg = config(config_rel);
    let inst = instance("golden");
    let args = [
        "run",
        cfg.to_str().unwrap(),
        "--mode",
        "lockstep",
        "--instance",
        &inst,
        "--trace",
        trace.to_str().unwrap(),
    ];
    let out = Reaped::spawn(backdrive(&args)).wait(TIMEOUT);
    assert!(
        out.status.success(),
        "backdrive run {config_rel} failed: {}\n{}",
        out.status,
        out.stderr
    );
    let bytes = std::fs::read(&trace).unwrap();
    Sha256::digest(&bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

#[test]
fn paper_lockstep_traces_match_committed_checksums() {
    let expected = golden();
    // Every paper config is covered: a new one without a checksum is an error, not a skip.
    let mut on_disk: Vec<String> = ["paper", "paper/1khz"]
        .iter()
        .flat_map(|d| {
            std::fs::read_dir(config(d))
                .unwrap()
                .flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "ron"))
                .map(|p| format!("{d}/{}", p.file_name().unwrap().to_string_lossy()))
                .collect::<Vec<_>>()
        })
        .collect();
    on_disk.sort();
    let mut listed: Vec<String> = expected.iter().map(|(_, c)| c.clone()).collect();
    listed.sort();
    assert_eq!(
        on_disk, listed,
        "configs/paper and the checksum list differ"
    );

    let dir = tempfile::tempdir().unwrap();
    let mut wrong = Vec::new();
    for (hash, cfg) in &expected {
        let got = trace_hash(cfg, dir.path());
        if &got != hash {
            wrong.push(format!("{cfg}: trace sha256 {got}, committed {hash}"));
        }
    }
    assert!(
        wrong.is_empty(),
        "lockstep traces changed:\n{}",
        wrong.join("\n")
    );
}
