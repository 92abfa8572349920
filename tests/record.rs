//! `sol run --record`: a short lockstep 7-Scenes run writes an MCAP file that the `mcap`
//! reader opens, with every channel in Foxglove's schemas, message counts that add up with
//! `report.json` (lockstep delivery is lossless, so what the recorder received is what its
//! topics sent, and what it wrote is that minus its counted drops), a JPEG frame that decodes,
//! depth maps of their size, and poses equal to `trajectory.tum`'s rows.

use sol_integration_tests as it;
use std::collections::BTreeMap;
use std::time::Duration;

const FRAMES: u64 = 30;

/// The MCAP topic and schema of every recorded channel (report key first).
const CHANNELS: [(&str, &str, &str); 9] = [
    ("image", "/camera/image", "foxglove.CompressedImage"),
    ("sensor_depth", "/camera/depth", "foxglove.RawImage"),
    ("depth", "/depth/depth", "foxglove.RawImage"),
    ("labels", "/depth/labels", "foxglove.RawImage"),
    ("pose", "/slam/pose", "foxglove.PoseInFrame"),
    ("keyframes", "/slam/keyframes", "sol.Keyframe"),
    ("loss", "/adapt/loss", "sol.Loss"),
    ("latency", "/latency", "sol.Latency"),
    (
        "calibration",
        "/camera/calibration",
        "foxglove.CameraCalibration",
    ),
];

/// Standard base64 (as Foxglove's JSON encoding writes `bytes`) back to bytes.
fn unbase64(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let bytes = s.trim_end_matches('=').as_bytes();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let mut n = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            n |= u32::from(val(c)) << (18 - 6 * i);
        }
        let b = n.to_be_bytes();
        out.extend_from_slice(&b[1..chunk.len()]);
    }
    out
}

fn timestamp_s(v: &serde_json::Value) -> f64 {
    let t = &v["timestamp"];
    t["sec"].as_u64().unwrap() as f64 + t["nsec"].as_u64().unwrap() as f64 * 1e-9
}

#[test]
fn a_recorded_run_opens_with_the_mcap_reader_and_adds_up_with_the_report() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = it::write_config(tmp.path(), &["camera", "depth", "slam"], "");
    let file = tmp.path().join("rec").join("run.mcap");
    let run_id = it::test_run_id("record");
    let max = FRAMES.to_string();
    let args = [
        "--mode",
        "lockstep",
        "--max-frames",
        &max,
        "--record",
        file.to_str().unwrap(),
    ];
    let mut run = it::SolRun::start(&cfg, &run_id, &args);
    let code = run.wait(Duration::from_secs(300));
    let report = run.report();
    assert_eq!(code, Some(0), "{report}");
    assert_eq!(
        report["services"]["recorder"]["final"], "Finished",
        "{report}"
    );
    assert_eq!(report["services"]["recorder"]["restarts"], 0, "{report}");
    let rec = &report["recording"];
    assert_eq!(rec["file"], file.display().to_string(), "{rec}");
    assert_eq!(rec["encode_errors"], 0, "{rec}");

    let bytes = std::fs::read(&file).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("summary section");
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut messages: BTreeMap<String, Vec<serde_json::Value>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        let t = &v["timestamp"];
        let ns = t["sec"].as_u64().unwrap() * 1_000_000_000 + t["nsec"].as_u64().unwrap();
        assert_eq!(m.log_time, ns, "{}", m.channel.topic);
        messages.entry(m.channel.topic.clone()).or_default().push(v);
    }
    let stats = summary.stats.as_ref().expect("statistics");
    assert_eq!(stats.message_count, counts.values().sum::<u64>());
    for (key, topic, schema) in CHANNELS {
        let ch = summary
            .channels
            .values()
            .find(|c| c.topic == topic)
            .unwrap_or_else(|| panic!("channel {topic} missing"));
        assert_eq!(ch.message_encoding, "json");
        let s = ch.schema.as_ref().unwrap();
        assert_eq!(
            (s.name.as_str(), s.encoding.as_str()),
            (schema, "jsonschema")
        );
        serde_json::from_slice::<serde_json::Value>(&s.data).unwrap();
        let c = &rec["channels"][key];
        let recorded = c["recorded"].as_u64().unwrap();
        assert_eq!(
            counts.get(topic).copied().unwrap_or(0),
            recorded,
            "{topic}: {c}"
        );
        let received = c["received"].as_u64().unwrap();
        let untracked = c["untracked"].as_u64().unwrap_or(0) + c["repeats"].as_u64().unwrap_or(0);
        let queue = c["dropped_by_queue"].as_u64().unwrap();
        assert_eq!(recorded + queue + untracked, received, "{topic}: {c}");
        // Lockstep delivery is lossless: the recorder received every sample sent.
        assert_eq!(received, c["sent"].as_u64().unwrap(), "{topic}: {c}");
    }
    let img = &rec["channels"]["image"];
    assert_eq!(
        report["frames"]["published"].as_u64(),
        Some(FRAMES),
        "{report}"
    );
    assert_eq!(img["received"].as_u64(), Some(FRAMES), "{img}");
    assert!(img["recorded"].as_u64().unwrap() > 0, "{img}");
    let depth = &rec["channels"]["depth"];
    assert!(depth["recorded"].as_u64().unwrap() > 0, "{depth}");

    // A frame decodes as the 640x480 JPEG it says it is.
    let frame = &messages["/camera/image"][0];
    assert_eq!(frame["format"], "jpeg");
    let jpeg = unbase64(frame["data"].as_str().unwrap());
    let decoded = image::load_from_memory_with_format(&jpeg, image::ImageFormat::Jpeg).unwrap();
    assert_eq!((decoded.width(), decoded.height()), (640, 480));
    // A depth map holds width x height little-endian u16 millimetres.
    let d = &messages["/depth/depth"][0];
    assert_eq!(d["encoding"], "16UC1");
    let (w, h) = (d["width"].as_u64().unwrap(), d["height"].as_u64().unwrap());
    assert_eq!(d["step"].as_u64(), Some(w * 2));
    let raw = unbase64(d["data"].as_str().unwrap());
    assert_eq!(raw.len() as u64, w * h * 2);
    let valid: Vec<u16> = raw
        .chunks_exact(2)
        .map(|b| u16::from_le_bytes([b[0], b[1]]))
        .filter(|v| *v > 0)
        .collect();
    // Kitchen depth: metres, not saturated.
    assert!(
        !valid.is_empty() && valid.iter().all(|v| *v < 20_000),
        "{:?}",
        &valid[..10.min(valid.len())]
    );

    // The calibration: once, at the first frame's time, with the dataset's intrinsics
    // (7-Scenes redkitchen's camera.toml: fx = fy = 585, cx = 320, cy = 240, no distortion).
    let cal = &messages["/camera/calibration"];
    assert_eq!(cal.len(), 1, "{cal:?}");
    let cal = &cal[0];
    assert_eq!(cal["frame_id"], frame["frame_id"]);
    assert_eq!(
        (cal["width"].as_u64(), cal["height"].as_u64()),
        (Some(640), Some(480))
    );
    assert_eq!(timestamp_s(cal), timestamp_s(frame));
    let k: Vec<f64> = cal["K"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(k, [585.0, 0.0, 320.0, 0.0, 585.0, 240.0, 0.0, 0.0, 1.0]);
    assert_eq!(cal["P"].as_array().unwrap().len(), 12);
    assert_eq!(cal["distortion_model"], "plumb_bob");
    assert!(cal["D"].as_array().unwrap().iter().all(|v| v == 0.0));

    // Every recorded pose is a row of trajectory.tum (same time, position, orientation).
    let tum = std::fs::read_to_string(run.out.join("trajectory.tum")).unwrap();
    let rows: Vec<Vec<f64>> = tum
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| l.split_whitespace().map(|x| x.parse().unwrap()).collect())
        .collect();
    let poses = messages.get("/slam/pose").cloned().unwrap_or_default();
    assert!(!poses.is_empty(), "no pose recorded: {rec}");
    if rec["channels"]["pose"]["dropped_by_queue"] == 0 {
        assert_eq!(poses.len(), rows.len(), "{rec}");
    }
    for p in &poses {
        assert_eq!(p["frame_id"], "world");
        let t = timestamp_s(p);
        let row = rows
            .iter()
            .find(|r| (r[0] - t).abs() < 1e-5)
            .unwrap_or_else(|| panic!("pose at {t} not in trajectory.tum"));
        let (pos, q) = (&p["pose"]["position"], &p["pose"]["orientation"]);
        let got = [
            pos["x"].as_f64().unwrap(),
            pos["y"].as_f64().unwrap(),
            pos["z"].as_f64().unwrap(),
            q["x"].as_f64().unwrap(),
            q["y"].as_f64().unwrap(),
            q["z"].as_f64().unwrap(),
            q["w"].as_f64().unwrap(),
        ];
        for (g, want) in got[..3].iter().zip(&row[1..4]) {
            assert!((g - want).abs() < 1e-6, "pose at {t}: {got:?} vs {row:?}");
        }
        // q and -q are one rotation.
        let dot: f64 = got[3..].iter().zip(&row[4..8]).map(|(a, b)| a * b).sum();
        assert!(
            (dot.abs() - 1.0).abs() < 1e-6,
            "pose at {t}: {got:?} vs {row:?}"
        );
    }
    // One latency row per pose message received, each naming its frame.
    let latency = &messages["/latency"];
    assert!(latency.iter().all(|l| l["frame_seq"].is_u64()));
    assert!(latency
        .iter()
        .any(|l| l["frame_to_pose_ms"].as_f64().is_some()));
    it::assert_no_processes(&run_id);
}
