use super::*;
use nalgebra::{Translation3, UnitQuaternion, Vector3};

fn cam() -> PinholeCamera {
    PinholeCamera::new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap()
}

/// Points 2 m in front of the keyframe, matched exactly in a neighbour whose camera sits at
/// `t` in the keyframe's frame, with the keyframe's orientation.
fn matches_from(t: Vector3<f64>) -> Vec<GateMatch> {
    let c = cam();
    (0..25)
        .map(|i| {
            let (u, v) = (100.0 + 20.0 * (i % 5) as f64, 100.0 + 20.0 * (i / 5) as f64);
            let p = c.unproject(u, v, 2.0);
            let q = c.project(&(p - t)).unwrap();
            GateMatch {
                u_kf: u as f32,
                v_kf: v as f32,
                depth_kf: 2.0,
                u_nb: q.x as f32,
                v_nb: q.y as f32,
            }
        })
        .collect()
}

/// Points 2 m in front of the keyframe; neighbour 0.1 m to the side.
fn matches() -> Vec<GateMatch> {
    matches_from(Vector3::new(0.1, 0.0, 0.0))
}

fn good() -> PoseQuality {
    PoseQuality {
        trust: PoseTrust::Tracked,
        inliers: 200,
        reproj_rmse_px: 1.0,
    }
}

fn judge(
    gate: &mut SupervisionGate,
    seqs: (u64, u64),
    kf: PoseQuality,
    nb: Option<PoseQuality>,
    baseline: f64,
) -> Result<(), GateReason> {
    let (c, m) = (cam(), matches_from(Vector3::new(baseline, 0.0, 0.0)));
    let t = Isometry3::from_parts(Translation3::new(baseline, 0.0, 0.0), Default::default());
    gate.judge(&PairEvidence {
        seq_t: seqs.0,
        seq_s: seqs.1,
        keyframe: kf,
        neighbour: nb,
        camera: &c,
        t_t_from_s: &t,
        matches: &m,
    })
}

#[test]
fn parallax_is_the_angle_at_the_points() {
    let (c, m) = (cam(), matches());
    // A point straight ahead at 2 m and a 0.1 m baseline: atan(0.1 / 2) ≈ 2.86°.
    let t = Isometry3::from_parts(Translation3::new(0.1, 0.0, 0.0), Default::default());
    let one = [GateMatch {
        u_kf: 320.0,
        v_kf: 240.0,
        depth_kf: 2.0,
        u_nb: 295.0,
        v_nb: 240.0,
    }];
    let mut none = m.clone();
    none.iter_mut().for_each(|x| x.depth_kf = 0.0);
    let median = |ms: &[GateMatch]| {
        let pair = PairEvidence {
            seq_t: 2,
            seq_s: 1,
            keyframe: good(),
            neighbour: None,
            camera: &c,
            t_t_from_s: &t,
            matches: ms,
        };
        median_parallax_deg(&pair, &mut Vec::new())
    };
    let a = median(&one).unwrap();
    assert!((a - 0.05f64.atan().to_degrees()).abs() < 1e-9, "{a}");
    assert_eq!(median(&none), None, "no match with depth: no parallax");
}

#[test]
fn each_check_refuses_its_case_and_counts_it() {
    let mut g = SupervisionGate::new(GateParams {
        max_reproj_rmse_px: 2.45,
        ..GateParams::default()
    });
    assert_eq!(judge(&mut g, (10, 5), good(), Some(good()), 0.1), Ok(()));
    let lost = PoseQuality {
        trust: PoseTrust::NoPose,
        ..good()
    };
    assert_eq!(
        judge(&mut g, (11, 5), good(), Some(lost), 0.1),
        Err(GateReason::NoPose)
    );
    let few = PoseQuality {
        inliers: 29,
        ..good()
    };
    assert_eq!(
        judge(&mut g, (12, 5), few, None, 0.1),
        Err(GateReason::FewInliers)
    );
    assert_eq!(
        judge(&mut g, (13, 5), good(), Some(few), 0.1),
        Err(GateReason::FewInliers),
        "the neighbour's quality is judged when known"
    );
    let loose = PoseQuality {
        reproj_rmse_px: 2.5,
        ..good()
    };
    assert_eq!(
        judge(&mut g, (14, 5), loose, None, 0.1),
        Err(GateReason::HighReprojection)
    );
    let nan = PoseQuality {
        reproj_rmse_px: f64::NAN,
        ..good()
    };
    assert_eq!(
        judge(&mut g, (15, 5), nan, None, 0.1),
        Err(GateReason::HighReprojection)
    );
    // 1 cm at 2 m: 0.29° < 1°.
    assert_eq!(
        judge(&mut g, (16, 5), good(), None, 0.01),
        Err(GateReason::LowParallax)
    );
    let c = g.counts();
    assert_eq!(c.used, 1);
    assert_eq!(c.gated_total(), 6);
    assert_eq!(c.gated(GateReason::FewInliers), 2);
    assert_eq!(c.gated(GateReason::HighReprojection), 2);
    assert_eq!(c.gated(GateReason::LowParallax), 1);
    assert_eq!(c.gated(GateReason::Recovering), 0);
}

#[test]
fn recovered_keyframes_and_pairs_across_them_are_refused() {
    let mut g = SupervisionGate::new(GateParams::default());
    let rec = PoseQuality {
        trust: PoseTrust::Recovering,
        ..good()
    };
    assert_eq!(
        judge(&mut g, (20, 10), rec, None, 0.1),
        Err(GateReason::Recovering)
    );
    // Neighbour before the recovered keyframe 20, keyframe after: across the recovery.
    assert_eq!(
        judge(&mut g, (30, 15), good(), None, 0.1),
        Err(GateReason::AcrossRecovery)
    );
    // Both after (or the neighbour is the recovered keyframe itself... which is refused as
    // Recovering when its quality is known).
    assert_eq!(judge(&mut g, (30, 20), good(), None, 0.1), Ok(()));
    assert_eq!(
        judge(&mut g, (30, 20), good(), Some(rec), 0.1),
        Err(GateReason::Recovering)
    );
    assert_eq!(judge(&mut g, (40, 30), good(), None, 0.1), Ok(()));
    // Switched off: recovery poses pass, other checks still apply.
    let mut g = SupervisionGate::new(GateParams {
        reject_recovering: false,
        ..GateParams::default()
    });
    assert_eq!(judge(&mut g, (20, 10), rec, None, 0.1), Ok(()));
    assert_eq!(judge(&mut g, (30, 15), good(), None, 0.1), Ok(()));
}

#[test]
fn a_disabled_gate_passes_everything_but_still_remembers_recoveries() {
    let mut g = SupervisionGate::new(GateParams {
        enabled: false,
        ..GateParams::default()
    });
    let bad = PoseQuality {
        trust: PoseTrust::Recovering,
        inliers: 0,
        reproj_rmse_px: 99.0,
    };
    assert_eq!(judge(&mut g, (20, 10), bad, None, 0.0), Ok(()));
    assert_eq!(g.counts().used, 1);
    assert_eq!(g.last_recovery_seq, Some(20));
}

#[test]
fn the_reprojection_check_is_off_at_zero() {
    let mut g = SupervisionGate::new(GateParams::default());
    assert_eq!(GateParams::default().max_reproj_rmse_px, 0.0);
    let loose = PoseQuality {
        reproj_rmse_px: 9.0,
        ..good()
    };
    assert_eq!(judge(&mut g, (10, 5), loose, None, 0.1), Ok(()));
}

/// The pair's own matches judge its pose: exact matches pass, the same matches under the
/// pose rotated by 5° (the poison bench's corruption) are refused as `InconsistentPose`,
/// with every tracking-quality field unchanged; the check is off at 0.
#[test]
fn a_pose_that_does_not_explain_its_matches_is_refused() {
    let c = cam();
    let centre = Vector3::new(0.1, 0.05, 0.03);
    let m = matches_from(centre);
    let exact = Isometry3::from_parts(Translation3::from(centre), Default::default());
    let err = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 5f64.to_radians());
    let poisoned = Isometry3::from_parts(Default::default(), err) * exact;
    let params = GateParams {
        max_epipolar_px: 2.0,
        ..GateParams::default()
    };
    let mut g = SupervisionGate::new(params);
    let judge = |g: &mut SupervisionGate, t: &Isometry3<f64>| {
        g.judge(&PairEvidence {
            seq_t: 10,
            seq_s: 5,
            keyframe: good(),
            neighbour: Some(good()),
            camera: &c,
            t_t_from_s: t,
            matches: &m,
        })
    };
    assert_eq!(judge(&mut g, &exact), Ok(()));
    assert!(g.last_epipolar_px().unwrap() < 0.01);
    assert_eq!(judge(&mut g, &poisoned), Err(GateReason::InconsistentPose));
    assert!(
        g.last_epipolar_px().unwrap() > 10.0,
        "{:?}",
        g.last_epipolar_px()
    );
    assert_eq!(g.counts().gated(GateReason::InconsistentPose), 1);
    assert_eq!(GateReason::InconsistentPose.name(), "inconsistent_pose");
    let mut off = SupervisionGate::new(GateParams {
        max_epipolar_px: 0.0,
        ..params
    });
    assert_eq!(judge(&mut off, &poisoned), Ok(()));
}
