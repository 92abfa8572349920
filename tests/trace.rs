//! `sol run --trace FILE.json` and the end-to-end latency paths of `report.json`, on one short
//! lockstep run of the full system (camera, depth with learning, SLAM).
//!
//! Free of timing luck: lockstep gives every frame to every service, and the learner is waited
//! for (`adapt.lockstep_wait_for_learning`) with the gate and the guard off and a batch of 2,
//! so refiners learned from a keyframe are swapped in within the run at any machine speed.

use sol_integration_tests as it;
use std::time::Duration;

const FRAMES: u64 = 60;

#[test]
fn a_traced_run_links_every_frame_across_services_and_reports_every_latency_path() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let cfg = tmp.path().join("config.toml");
    std::fs::write(
        &cfg,
        format!(
            "[run]\nshared_dir = {:?}\ndataset = \"data/7scenes-redkitchen\"\nout_dir = {:?}\n\
             services = [\"camera\", \"depth\", \"slam\"]\nadapt = true\n\
             [adapt]\nlockstep_wait_for_learning = true\nsteps_per_keyframe = 1\n\
             [adapt.gate]\nenabled = false\n[adapt.guard]\nenabled = false\n\
             [adapt.optim]\nbatch_size = 2\n",
            it::shared_dir().display().to_string(),
            out.display().to_string(),
        ),
    )
    .unwrap();
    let trace_file = tmp.path().join("trace.json");
    let run_id = it::test_run_id("trace");
    let frames = FRAMES.to_string();
    let trace_arg = trace_file.display().to_string();
    let mut run = it::SolRun::start(
        &cfg,
        &run_id,
        &[
            "--mode",
            "lockstep",
            "--max-frames",
            &frames,
            "--stride",
            "2",
            "--trace",
            &trace_arg,
        ],
    );
    let code = run.wait(Duration::from_secs(300));
    assert_eq!(code, Some(0), "sol run exit");
    it::assert_no_processes(&run_id);

    // The trace: valid for the viewers (sol_trace::check: nesting, s→f per flow, flow points
    // bound to spans, monotone per thread, inside the run's window) ...
    let text = std::fs::read_to_string(&trace_file).expect("trace file written");
    let trace: serde_json::Value = serde_json::from_str(&text).expect("trace is JSON");
    assert_eq!(trace["displayTimeUnit"], "ms");
    let c = sol_trace::check::check(&trace).unwrap_or_else(|e| panic!("{e}"));
    // ... with spans from every service, the stages named in the issue among them ...
    for (service, names) in [
        ("camera", &["decode", "publish"][..]),
        (
            "depth",
            &["inference", "segmentation", "learning step", "refiner swap"][..],
        ),
        ("slam", &["tracking", "extract", "pose", "local BA"][..]),
    ] {
        let have = c
            .names_per_process
            .get(service)
            .unwrap_or_else(|| panic!("no spans from {service}: {:?}", c.spans_per_process));
        for n in names {
            assert!(have.contains(*n), "{service} has no {n:?} span: {have:?}");
        }
    }
    // ... and a flow for every frame the camera published (seq = dataset index: stride 2).
    let published: Vec<u64> = (0..FRAMES).map(|i| i * 2).collect();
    for seq in &published {
        assert!(c.flow_ids.contains(seq), "frame {seq} has no flow");
        assert!(c.frames.contains(seq), "frame {seq} has no span");
    }
    // A frame's flow crosses processes: camera → depth → slam at least.
    let events = trace["traceEvents"].as_array().unwrap();
    let pid_of = |name: &str| {
        events
            .iter()
            .find(|e| e["name"] == "process_name" && e["args"]["name"] == name)
            .and_then(|e| e["pid"].as_u64())
            .unwrap_or_else(|| panic!("no process {name}"))
    };
    let (camera, depth, slam) = (pid_of("camera"), pid_of("depth"), pid_of("slam"));
    let pids_of_flow = |id: u64| -> Vec<u64> {
        events
            .iter()
            .filter(|e| e["cat"] == "frame" && e["id"] == id)
            .filter_map(|e| e["pid"].as_u64())
            .collect()
    };
    let f = pids_of_flow(published[10]);
    for p in [camera, depth, slam] {
        assert!(
            f.contains(&p),
            "flow of frame {} misses pid {p}: {f:?}",
            published[10]
        );
    }

    // report.json: every end-to-end path has values, percentiles and a histogram holding them.
    let r = run.report();
    let paths = &r["realtime"]["latency_paths"];
    for key in [
        "publish_to_depth",
        "publish_to_pose",
        "keyframe_to_refined_inference",
    ] {
        let p = &paths[key];
        let count = p["count"].as_u64().unwrap_or(0);
        assert!(count > 0, "{key} empty: {paths}");
        let hist: u64 = p["histogram"]["counts"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|c| c.as_u64())
            .sum();
        assert_eq!(hist, count, "{key}: {p}");
        let q = |k: &str| p[k].as_f64().unwrap();
        assert!(
            q("p50") <= q("p90") && q("p90") <= q("p99") && q("p99") <= q("max"),
            "{p}"
        );
    }
    assert_eq!(paths["publish_to_depth"]["count"], FRAMES, "{paths}");
    assert_eq!(paths["publish_to_pose"]["count"], FRAMES, "{paths}");
    // One definition: the publish → pose path is the glass-to-pose histogram.
    assert_eq!(
        paths["publish_to_pose"]["p99"],
        r["realtime"]["glass_to_pose_ms"]["p99"]
    );
    assert_eq!(r["services"]["depth"]["counters"]["trace_spans_dropped"], 0);
}
