//! Map bookkeeping tests.

use super::*;
use crate::features::Keypoint;

fn kp(x: f32, level: u8) -> Keypoint {
    Keypoint {
        x,
        y: 10.0,
        level,
        angle: 0.0,
        response: 1.0,
        size: 31.0,
    }
}

fn keyframe(seq: u64, n: usize, tx: f64) -> KeyFrame {
    KeyFrame {
        id: 0,
        frame_seq: seq,
        timestamp: seq as f64,
        pose_cw: Isometry3::translation(-tx, 0.0, 0.0),
        keypoints: (0..n).map(|i| kp(i as f32, (i % 3) as u8)).collect(),
        descriptors: (0..n).map(|i| Descriptor([i as u64, 0, 0, 0])).collect(),
        depth: vec![1.0; n],
        map_points: vec![None; n],
        covisibility: BTreeMap::new(),
        parent: None,
    }
}

#[test]
fn covisibility_links_keyframes_sharing_points() {
    let mut map = Map::new(1.2, 8);
    let a = map.add_keyframe(keyframe(0, 40, 0.0));
    let b = map.add_keyframe(keyframe(5, 40, 0.1));
    let c = map.add_keyframe(keyframe(9, 40, 0.2));
    for i in 0..20 {
        let p = map.add_point(Vector3::new(i as f64 * 0.1, 0.0, 2.0), a, i);
        map.add_observation(p, b, i);
        if i < 5 {
            map.add_observation(p, c, i);
        }
    }
    for k in [a, b, c] {
        map.update_connections(k);
    }
    let kb = map.keyframe(b).unwrap();
    assert_eq!(kb.covisibility.get(&a), Some(&20));
    assert_eq!(kb.parent, Some(a));
    // c shares only 5 (< 15) but still gets its best link.
    assert_eq!(map.keyframe(c).unwrap().covisibility.len(), 1);
    assert_eq!(map.keyframe(a).unwrap().best_covisible(1), vec![b]);
    // Erasing b removes its links and its observations.
    map.erase_keyframe(b);
    assert!(!map.keyframe(a).unwrap().covisibility.contains_key(&b));
    assert_eq!(map.point(0).unwrap().observations.len(), 2);
    assert_eq!(map.n_keyframes(), 2);
    assert_eq!(map.database.len(), 2);
}

#[test]
fn point_range_and_level_prediction() {
    let mut map = Map::new(1.2, 8);
    let a = map.add_keyframe(keyframe(0, 3, 0.0));
    // Keypoint 2 is at level 2, point 2 m away.
    let p = map.add_point(Vector3::new(0.0, 0.0, 2.0), a, 2);
    let mp = map.point(p).unwrap();
    assert!((mp.max_distance - 2.0 * 1.44).abs() < 1e-5);
    assert!((mp.min_distance - mp.max_distance / 1.2f64.powi(7)).abs() < 1e-5);
    assert_eq!(mp.predict_level(2.0, 1.2, 8), 2);
    assert_eq!(mp.predict_level(100.0, 1.2, 8), 0);
    assert!((mp.normal - Vector3::z()).norm() < 1e-12);
    // Erasing the only observation with min_obs = 1 deletes the point.
    map.erase_observation(p, a, 1);
    assert!(map.point(p).is_none());
    assert_eq!(map.keyframe(a).unwrap().map_points[2], None);
}

#[test]
fn median_descriptor_picks_the_central_one() {
    let d = |x: u64| Descriptor([x, 0, 0, 0]);
    // 0b0111 is within 1 bit of every other one; the rest have median distance 2.
    let descs = [d(0b0011), d(0b0111), d(0b1111), d(0b0110), d(0b0101)];
    assert_eq!(point::median_descriptor(&descs), Some(d(0b0111)));
    assert_eq!(point::median_descriptor(&[]), None);
}
