//! `sol run` command line: the stride and drop options reach the configuration and are
//! validated before any service starts.

use std::process::Command;

fn sol(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sol"))
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn stride_and_drop_flags_are_documented_and_validated() {
    let help = String::from_utf8_lossy(&sol(&["run", "--help"]).stdout).to_string();
    assert!(
        help.contains("--stride")
            && help.contains("--stride-offset")
            && help.contains("--drop-fraction"),
        "{help}"
    );
    for (flag, value, key) in [
        ("--stride", "0", "run.frame_stride"),
        ("--stride-offset", "1", "run.frame_stride_offset"),
        ("--drop-fraction", "1.5", "run.drop_fraction"),
    ] {
        let out = sol(&["run", "config/7scenes-rgbd.toml", flag, value]);
        assert_eq!(out.status.code(), Some(1), "{flag} {value}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(key) && err.contains("7scenes-rgbd.toml"),
            "{flag} {value}: {err}"
        );
    }
    let out = sol(&["run", "config/7scenes-rgbd.toml", "--stride", "x"]);
    assert_eq!(out.status.code(), Some(2), "clap rejects a non-number");
}
