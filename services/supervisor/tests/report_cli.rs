//! `sol report RUN_DIR` end to end on a run folder built from real 7-Scenes data: every chart
//! is drawn from the inputs it names, the numbers in it are the ones the inputs imply, the page
//! is well-formed, and a missing input is a visible note rather than a silent gap.

use serde_json::json;
use sol_datasets::{
    depth_png_path, open_dataset, write_depth_png, Frame, FrameSource, OpenOptions,
};
use std::path::{Path, PathBuf};
use std::process::Command;

fn dataset() -> PathBuf {
    std::env::var_os("SOL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared"))
        .join("data/7scenes-redkitchen")
}

fn sol(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_sol"))
        .args(args)
        .output()
        .unwrap()
}

/// Every element closes in order (void `<meta>` and self-closing tags aside): a page a browser
/// would have to repair is a failure here.
fn assert_well_formed(html: &str) {
    let mut stack: Vec<String> = Vec::new();
    let mut rest = html;
    while let Some(i) = rest.find('<') {
        let j = rest[i..].find('>').expect("unclosed tag") + i;
        let tag = &rest[i + 1..j];
        rest = &rest[j + 1..];
        if tag.starts_with('!') || tag.ends_with('/') {
            continue;
        }
        let name: String = tag
            .trim_start_matches('/')
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric())
            .collect();
        if name == "meta" {
            continue;
        }
        if tag.starts_with('/') {
            assert_eq!(
                stack.pop().as_deref(),
                Some(name.as_str()),
                "closing </{name}>"
            );
        } else {
            stack.push(name);
        }
    }
    assert!(stack.is_empty(), "unclosed: {stack:?}");
}

/// A run folder: trajectory = ground truth × 0.5 + offset (exact under Sim(3)) with a
/// 10-frame gap, depth = dataset depth × `depth_gain(pixel)`, a loss curve with a roll-back,
/// a restart and the stop step, one fault, CPU and latency figures.
fn make_run(dir: &Path, depth_gain: impl Fn(usize) -> f32) {
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    let gt = std::fs::read_to_string(dataset().join("groundtruth.txt")).unwrap();
    let mut tum = String::new();
    let mut frames = String::from("seq,time_s,state\n");
    for (k, line) in gt
        .lines()
        .filter(|l| !l.starts_with('#'))
        .take(80)
        .enumerate()
    {
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect();
        if (30..40).contains(&k) {
            continue; // frames without pose
        }
        let p = [v[1] * 0.5 + 1.0, v[2] * 0.5 - 2.0, v[3] * 0.5 + 0.3];
        tum.push_str(&format!(
            "{:.6} {} {} {} {} {} {} {}\n",
            v[0], p[0], p[1], p[2], v[4], v[5], v[6], v[7]
        ));
        frames.push_str(&format!("{k},{:.6},ok\n", v[0]));
    }
    std::fs::write(dir.join("trajectory.tum"), tum).unwrap();
    std::fs::write(dir.join("frames.csv"), frames).unwrap();
    let mut src = open_dataset(
        &dataset(),
        &OpenOptions {
            depth: true,
            ..Default::default()
        },
    )
    .unwrap();
    let mut f = Frame::default();
    let mut png = Vec::new();
    for _ in 0..5 {
        assert!(src.read_next(&mut f).unwrap());
        let d: Vec<f32> = f
            .depth
            .iter()
            .enumerate()
            .map(|(i, z)| z * depth_gain(i))
            .collect();
        let p = depth_png_path(&dir.join("depth"), f.timestamp);
        write_depth_png(
            &p,
            f.width,
            f.height,
            &d,
            sol_datasets::PRED_DEPTH_SCALE,
            &mut png,
        )
        .unwrap();
    }
    let header = "step,total,photometric,smoothness,geometric,depth,lr,step_ms,keyframe_seq,ema,variance,stopped,guard,val_candidate,val_accepted,val_frozen,holdout";
    let rows = [
        "1,0.20,0.1,0.01,0.05,0.1,1e-4,900,10,0.20,,0,,,,,",
        "2,0.18,0.1,0.01,0.05,0.1,1e-4,900,12,0.19,,0,waiting,,,,1",
        "3,0.17,0.1,0.01,0.05,0.1,1e-4,900,14,0.18,,1,rolled_back,0.15,0.12,0.12,3",
        "2,0.16,0.1,0.01,0.05,0.1,1e-4,900,16,0.17,,0,,,,,",
    ];
    std::fs::write(
        dir.join("loss.csv"),
        format!("{header}\n{}\n", rows.join("\n")),
    )
    .unwrap();
    let report = json!({
        "run_id": "rtest",
        "dataset": dataset().display().to_string(),
        "mode": "realtime",
        "duration_s": 3.0,
        "outcome": {"useful": true, "poses": 70, "warnings": []},
        "learning": {"stopped_at_step": 3, "guard": {"checks": 2, "accepted": 0, "rolled_back": 1}},
        "tracking": {"time_ms": {"p50": 9.0, "p99": 20.0},
                     "stage_ms": {"extract": {"p50": 6.0, "p90": 7.0, "p99": 8.0}}},
        "realtime": {
            "cpu_s": {"camera": 0.5, "depth": 2.0, "slam": 1.0, "total": 3.5},
            "latency_paths": {"glass_to_pose": {"count": 3, "p50": 12.0, "p99": 30.0,
                "histogram": {"le_ms": [10.0, 20.0, 50.0], "counts": [0, 2, 1, 0]}}}
        },
        "faults": [{"service": "slam", "fault": "kill:slam@frame:30", "action": "kill",
                    "camera_seq": 30, "detected_after_ms": 50.0, "restarted_after_ms": 150.0,
                    "frames_without_pose": 10, "outcome": "restarted"}]
    });
    std::fs::write(dir.join("report.json"), report.to_string()).unwrap();
}

#[test]
fn every_chart_is_drawn_from_its_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let (run, base) = (tmp.path().join("adapted"), tmp.path().join("frozen"));
    make_run(&run, |_| 2.0); // a pure scale: median scaling makes it exact
    make_run(&base, |i| if i % 2 == 0 { 1.0 } else { 1.5 });
    let out_html = tmp.path().join("page.html");
    let out = sol(&[
        "report",
        run.to_str().unwrap(),
        "--baseline",
        base.to_str().unwrap(),
        "--out",
        out_html.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!stdout.contains("not drawn"), "{stdout}");
    let html = std::fs::read_to_string(&out_html).unwrap();
    assert_well_formed(&html);
    for id in [
        "trajectory-top",
        "ate-over-time",
        "depth-over-time",
        "loss",
        "latency-glass_to_pose",
        "latency-stages",
        "cpu",
        "fault-timeline",
    ] {
        assert!(
            html.contains(&format!(r#"id="{id}""#)),
            "chart {id} missing"
        );
    }
    // Sim(3) undoes the scale and offset exactly: ATE 0.00 cm for both runs.
    assert_eq!(
        html.matches("<td class=\"n\">0.00</td>").count(),
        2,
        "ATE cells"
    );
    // The 10-frame gap breaks the run's line into two pieces in the top view.
    let top = html.split(r#"id="trajectory-top""#).nth(1).unwrap();
    let run_path = top.split("<path class=\"series\" d=\"").nth(2).unwrap();
    let d = run_path.split('"').next().unwrap();
    assert_eq!(d.matches('M').count(), 2, "{d}");
    // Depth: the pure scale is AbsRel 0 after median scaling, the uneven gain is not.
    assert!(html.contains("<td>adapted</td><td class=\"n\">5</td><td class=\"n\">0.0000</td>"));
    let frozen = html
        .split("<td>frozen</td><td class=\"n\">5</td><td class=\"n\">")
        .nth(1);
    let abs_rel: f64 = frozen.unwrap().split('<').next().unwrap().parse().unwrap();
    assert!(abs_rel > 0.1, "{abs_rel}");
    // Loss: the roll-back, the learner restart (step 3 → 2) and the stop step are marked.
    let loss = html
        .split(r#"id="loss""#)
        .nth(1)
        .unwrap()
        .split("</svg>")
        .next()
        .unwrap();
    for label in ["rolled back", "learner restarted", "stop rule (step 3)"] {
        assert!(loss.contains(label), "{label}");
    }
    // The fault is on the slam lane with its detection and restart.
    let tl = html.split(r#"id="fault-timeline""#).nth(1).unwrap();
    assert!(tl.contains("kill:slam@frame:30: detected after 50 ms"));
    assert!(tl.contains("kill:slam@frame:30: restarted after 150 ms"));
}

#[test]
fn a_folder_without_report_json_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let out = sol(&["report", tmp.path().to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("report.json"), "{err}");
}

#[test]
fn missing_inputs_are_named_on_the_page() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("report.json"), r#"{"mode":"lockstep"}"#).unwrap();
    let out = sol(&["report", tmp.path().to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    for missing in [
        "names no dataset",
        "loss.csv",
        "realtime.cpu_s",
        "frames.csv",
    ] {
        assert!(stdout.contains(missing), "{missing}: {stdout}");
    }
    let html = std::fs::read_to_string(tmp.path().join("report.html")).unwrap();
    assert_well_formed(&html);
}
