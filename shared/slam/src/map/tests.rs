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

/// A map with culled slots, covisibility and a spanning tree.
fn persisted_fixture() -> Map {
    let mut map = Map::new(1.2, 8);
    let a = map.add_keyframe(keyframe(0, 40, 0.0));
    let b = map.add_keyframe(keyframe(5, 40, 0.1));
    let c = map.add_keyframe(keyframe(9, 40, 0.2));
    for i in 0..30 {
        let p = map.add_point(Vector3::new(i as f64 * 0.1, 0.0, 2.0), a, i);
        map.add_observation(p, b, i);
        if i % 2 == 0 {
            map.add_observation(p, c, i);
        }
        map.update_point(p);
    }
    map.update_connections(b);
    map.update_connections(c);
    map.erase_point(3);
    map
}

#[test]
fn encoded_map_decodes_to_the_same_map() {
    let map = persisted_fixture();
    let mut bytes = Vec::new();
    map.encode(&mut bytes);
    let back = Map::decode(&bytes).expect("decode");
    let mut again = Vec::new();
    back.encode(&mut again);
    assert_eq!(bytes, again, "decode ∘ encode is the identity on bytes");
    assert_eq!(back.n_keyframes(), 3);
    assert_eq!(back.n_points(), map.n_points());
    assert!(
        back.point(3).is_none(),
        "an erased slot stays empty (ids keep their meaning)"
    );
    let (k, k0) = (back.keyframe(2).unwrap(), map.keyframe(2).unwrap());
    assert_eq!(k.pose_cw, k0.pose_cw);
    assert_eq!(k.keypoints, k0.keypoints);
    assert_eq!(k.covisibility, k0.covisibility);
    assert_eq!(k.parent, k0.parent);
    assert_eq!(back.database.len(), 3);
}

#[test]
fn damaged_map_bytes_are_errors_not_panics() {
    let mut bytes = Vec::new();
    persisted_fixture().encode(&mut bytes);
    assert_eq!(Map::decode(b"SOL").unwrap_err(), MapDecodeError::Magic);
    assert_eq!(
        Map::decode(b"not a map file").unwrap_err(),
        MapDecodeError::Magic
    );
    let mut v2 = bytes.clone();
    v2[8] = 2;
    assert!(matches!(
        Map::decode(&v2),
        Err(MapDecodeError::Version { found: 2, .. })
    ));
    let mut flipped = bytes.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x40;
    assert_eq!(Map::decode(&flipped).unwrap_err(), MapDecodeError::Checksum);
    // Every truncation is an error (a torn file), none panics.
    for n in 0..bytes.len() {
        assert!(Map::decode(&bytes[..n]).is_err(), "truncated at {n}");
    }
}

#[test]
fn hostile_counts_and_ids_are_rejected_before_use() {
    // A well-formed checksum over nonsense: a huge keyframe count must not allocate.
    let mut body = Vec::new();
    body.extend_from_slice(b"SOLMAP\0\x01");
    body.extend_from_slice(&1u32.to_le_bytes());
    body.extend_from_slice(&1.2f32.to_le_bytes());
    body.extend_from_slice(&8u32.to_le_bytes());
    body.extend_from_slice(&u32::MAX.to_le_bytes());
    let seal = |mut b: Vec<u8>| {
        let sum = persist::checksum(&b);
        b.extend_from_slice(&sum.to_le_bytes());
        b
    };
    assert!(matches!(
        Map::decode(&seal(body)),
        Err(MapDecodeError::Truncated { .. })
    ));
}

/// `replace_point` moves every observation of the old point to the survivor, empties the slot
/// of a keyframe that already observes the survivor, sums the counters, and the old id
/// resolves to the survivor (also through a chain); the graph follows after
/// `update_connections`.
#[test]
fn a_replaced_point_is_gone_from_every_keyframe_and_resolves_to_its_survivor() {
    let mut map = Map::new(1.2, 8);
    let a = map.add_keyframe(keyframe(0, 40, 0.0));
    let b = map.add_keyframe(keyframe(5, 40, 0.1));
    let c = map.add_keyframe(keyframe(9, 40, 0.2));
    // 20 points seen by a and b; 20 duplicates of the same landmarks seen by c only.
    let mut dup = Vec::new();
    for i in 0..20 {
        let p = map.add_point(Vector3::new(i as f64 * 0.1, 0.0, 2.0), a, i);
        map.add_observation(p, b, i);
        dup.push(map.add_point(Vector3::new(i as f64 * 0.1, 0.0, 2.0), c, i));
    }
    for k in [a, b, c] {
        map.update_connections(k);
    }
    assert!(!map.keyframe(c).unwrap().covisibility.contains_key(&a));
    for (i, &q) in dup.iter().enumerate() {
        let p = map.keyframe(a).unwrap().map_points[i].unwrap();
        map.point_mut(q).unwrap().found = 3;
        let touched = map.replace_point(q, p);
        assert_eq!(touched, vec![c]);
        assert!(map.point(q).is_none());
        assert_eq!(map.resolve(q), Some(p));
        assert_eq!(map.keyframe(c).unwrap().map_points[i], Some(p));
        let mp = map.point(p).unwrap();
        assert_eq!(mp.observations.len(), 3);
        assert_eq!(mp.found, 1 + 3);
    }
    map.update_connections(c);
    assert_eq!(map.keyframe(c).unwrap().covisibility.get(&a), Some(&20));
    assert_eq!(map.keyframe(a).unwrap().covisibility.get(&c), Some(&20));
    // A keyframe observing both: its slot of the replaced point is emptied.
    let p0 = map.keyframe(a).unwrap().map_points[0].unwrap();
    let extra = map.add_point(Vector3::new(0.0, 0.0, 2.0), a, 30);
    map.replace_point(extra, p0);
    assert_eq!(map.keyframe(a).unwrap().map_points[30], None);
    assert_eq!(map.point(p0).unwrap().observations.get(&a), Some(&0));
    // Chains: extra → p0 → p1.
    let p1 = map.keyframe(a).unwrap().map_points[1].unwrap();
    map.replace_point(p0, p1);
    assert_eq!(map.resolve(extra), Some(p1));
    // A frame holding p0 and p1 keeps p1 once; one holding only the chain gets p1.
    let mut slots = vec![Some(p0), Some(p1), None, Some(extra)];
    assert_eq!(map.follow_replaced(&mut slots), 2);
    assert_eq!(slots, vec![None, Some(p1), None, None]);
    let mut alone = vec![Some(extra)];
    map.follow_replaced(&mut alone);
    assert_eq!(alone, vec![Some(p1)]);
    // A point deleted without replacement resolves to nothing.
    map.erase_point(p1);
    assert_eq!(map.resolve(extra), None);
}

/// A culled keyframe's pose resolves through its parent: it keeps its pose relative to the
/// parent at culling and follows the parent when a later BA moves it, also across a chain
/// of culled keyframes; a cleared map resolves nothing.
#[test]
fn culled_keyframe_pose_follows_its_parent() {
    let mut map = Map::new(1.2, 8);
    let a = map.add_keyframe(keyframe(0, 4, 0.0));
    let b = map.add_keyframe(keyframe(5, 4, 0.1));
    let c = map.add_keyframe(keyframe(9, 4, 0.3));
    map.keyframe_mut(b).unwrap().parent = Some(a);
    map.keyframe_mut(c).unwrap().parent = Some(b);
    let rot = Isometry3::rotation(Vector3::new(0.0, 0.02, 0.0));
    map.keyframe_mut(c).unwrap().pose_cw = rot * map.keyframe(c).unwrap().pose_cw;
    let (a_cw, b_cw, c_cw) = (
        map.keyframe(a).unwrap().pose_cw,
        map.keyframe(b).unwrap().pose_cw,
        map.keyframe(c).unwrap().pose_cw,
    );
    assert_eq!(map.keyframe_pose(c), Some(c_cw));
    map.erase_keyframe(c);
    map.erase_keyframe(b);
    assert!(map.keyframe(c).is_none() && map.keyframe(b).is_none());
    let close = |x: Isometry3<f64>, y: Isometry3<f64>| (x.inverse() * y).to_homogeneous();
    let near = |x: Isometry3<f64>, y: Isometry3<f64>| {
        (close(x, y) - nalgebra::Matrix4::identity()).norm() < 1e-12
    };
    assert!(near(map.keyframe_pose(b).unwrap(), b_cw));
    assert!(near(map.keyframe_pose(c).unwrap(), c_cw));
    // A BA moves the surviving root: both culled keyframes move with it, rigidly.
    let shift = Isometry3::translation(0.05, -0.02, 0.01);
    map.keyframe_mut(a).unwrap().pose_cw = a_cw * shift;
    assert!(near(map.keyframe_pose(c).unwrap(), c_cw * shift));
    assert!(near(map.keyframe_pose(b).unwrap(), b_cw * shift));
    map.clear();
    assert_eq!(map.keyframe_pose(c), None);
    assert_eq!(map.keyframe_pose(a), None);
}
