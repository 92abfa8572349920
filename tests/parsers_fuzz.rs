//! Parsers of user input cannot be crashed (issue 15, item 5): every reader of a file a user
//! hands sol — TUM / KITTI / EuRoC index, calibration and trajectory files, `camera.toml`,
//! `sensor.yaml`, the run config, `.npy` LiDAR depth, a network's `graph.json`, PNG / JPEG
//! frames, the pipe source string — is fed real files from `../shared` mutated at random
//! (bytes flipped, inserted, deleted, truncated, and numbers swapped for 0, −1, NaN, 1e309,
//! 2⁶⁴…). Each must return a value or a typed error whose message names the file; a panic
//! fails the test with the case's seed, and the input that panicked is written to
//! `target/fuzz-failures/` to reproduce it.
//!
//! Cases are seeded (`SOL_FUZZ_SEED`, default 1), so a run is reproducible. `SOL_FUZZ_CASES`
//! sets the cases per parser (default 200: a few thousand in the default suite);
//! `tools/parser_fuzz.sh` runs 10⁶ in all. (Not proptest: its regex-syntax features would
//! rebuild tokenizers and candle for the test profile, minutes on every cold CI build.)

use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};

/// What a failed check returns (the message of the failure).
type TestCaseError = String;
type Rng64 = rand::rngs::StdRng;

macro_rules! prop_assert {
    ($cond:expr, $($fmt:tt)+) => {
        if !$cond {
            return Err(format!($($fmt)+));
        }
    };
}

fn shared() -> PathBuf {
    std::env::var_os("SOL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared"))
}

fn cases() -> u32 {
    std::env::var("SOL_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200)
}

fn seed() -> u64 {
    std::env::var("SOL_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1)
}

/// Runs `case` `n` times with seeded generators; a panic or an `Err` fails with the case
/// number and seed (the panicking input is whatever `case` last wrote into its temp folder,
/// and `apply` also keeps a copy of the last mutated input under `target/fuzz-failures/`).
fn fuzz(name: &str, n: u32, case: impl Fn(&mut Rng64) -> Result<(), String>) {
    let base = seed();
    for k in 0..n {
        let s = base.wrapping_mul(1_000_003).wrapping_add(k as u64);
        let mut rng = Rng64::seed_from_u64(s);
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| case(&mut rng)));
        match r {
            Ok(Ok(())) => {}
            Ok(Err(e)) => panic!("{name}: case {k} (seed {s}): {e}"),
            Err(_) => {
                let kept = keep_failure(name);
                panic!("{name}: case {k} (seed {s}) panicked; input kept at {kept}")
            }
        }
    }
}

thread_local! {
    static LAST_INPUT: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
}

fn keep_failure(name: &str) -> String {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/fuzz-failures");
    let _ = std::fs::create_dir_all(&dir);
    let p = dir.join(name);
    LAST_INPUT.with(|b| {
        let _ = std::fs::write(&p, &*b.borrow());
    });
    p.display().to_string()
}

/// Values that break naive parsers: zero, negative, non-finite, beyond f64 / u64 / u32.
const TOKENS: &[&str] = &[
    "0",
    "-1",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e309",
    "-0",
    "",
    "18446744073709551616",
    "4294967296",
    "-9223372036854775809",
    "0.0",
    "1e-320",
    "\"",
    "[",
    "{",
    "=",
    ",",
    "#",
    "\n",
];

/// A position drawn uniformly, mapped onto whatever length the input has when it is used.
#[derive(Debug, Clone, Copy)]
struct Index(u64);

impl Index {
    fn index(self, n: usize) -> usize {
        (self.0 % n.max(1) as u64) as usize
    }
}

/// One edit of an input.
#[derive(Debug, Clone)]
enum Edit {
    /// XOR one byte.
    Flip(Index, u8),
    /// Insert bytes.
    Insert(Index, Vec<u8>),
    /// Remove up to n bytes.
    Delete(Index, usize),
    /// Cut the file.
    Truncate(Index),
    /// Replace the k-th number in the text with a token.
    Number(Index, usize),
}

fn edit(r: &mut Rng64) -> Edit {
    let i = Index(r.random());
    match r.random_range(0..7) {
        0 => Edit::Flip(i, r.random_range(1..=255)),
        1 => {
            let n = r.random_range(1..8);
            Edit::Insert(i, (0..n).map(|_| r.random()).collect())
        }
        2 => Edit::Delete(i, r.random_range(1..64)),
        3 => Edit::Truncate(i),
        _ => Edit::Number(i, r.random_range(0..TOKENS.len())),
    }
}

/// One to five edits.
fn edits(r: &mut Rng64) -> Vec<Edit> {
    let n = r.random_range(1..6);
    (0..n).map(|_| edit(r)).collect()
}

/// Only number edits (for large structured files, where byte noise only tests the JSON lexer).
fn number_edits(r: &mut Rng64) -> Vec<Edit> {
    let n = r.random_range(1..4);
    (0..n)
        .map(|_| Edit::Number(Index(r.random()), r.random_range(0..TOKENS.len())))
        .collect()
}

/// Byte ranges of the numbers in `b` (digits with sign, point and exponent).
fn numbers(b: &[u8]) -> Vec<(usize, usize)> {
    let mut v = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() {
            let mut s = i;
            if s > 0 && b[s - 1] == b'-' {
                s -= 1;
            }
            let mut e = i;
            while e < b.len() && (b[e].is_ascii_digit() || matches!(b[e], b'.' | b'e' | b'E')) {
                e += 1;
            }
            v.push((s, e));
            i = e;
        } else {
            i += 1;
        }
    }
    v
}

fn apply(seed: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for e in edits {
        let n = b.len().max(1);
        match e {
            Edit::Flip(i, x) => {
                if !b.is_empty() {
                    let k = i.index(n);
                    b[k] ^= x;
                }
            }
            Edit::Insert(i, bytes) => {
                let k = i.index(n + 1).min(b.len());
                b.splice(k..k, bytes.iter().copied());
            }
            Edit::Delete(i, len) => {
                if !b.is_empty() {
                    let k = i.index(n);
                    let end = (k + len).min(b.len());
                    b.drain(k..end);
                }
            }
            Edit::Truncate(i) => {
                let k = i.index(n + 1).min(b.len());
                b.truncate(k);
            }
            Edit::Number(i, t) => {
                let nums = numbers(&b);
                if !nums.is_empty() {
                    let (s, e) = nums[i.index(nums.len())];
                    b.splice(s..e, TOKENS[*t].bytes());
                }
            }
        }
    }
    LAST_INPUT.with(|l| l.borrow_mut().clone_from(&b));
    b
}

/// A parser's error must say which file it is about.
fn names_file<T, E: std::fmt::Display>(r: Result<T, E>, file: &str) -> Result<(), TestCaseError> {
    if let Err(e) = r {
        let msg = e.to_string();
        prop_assert!(msg.contains(file), "error does not name {file}: {msg}");
    }
    Ok(())
}

/// A fresh scratch folder for one case, on tmpfs (`/dev/shm`) where there is one. Creating and
/// deleting a folder per case on a disk file system is journal work: on ext4 it was 5 ms of
/// I/O wait per case (90 000 cases of one parser took over 10 minutes, 75 % of the CPU in the
/// kernel), against microseconds in memory.
fn scratch() -> tempfile::TempDir {
    let shm = Path::new("/dev/shm");
    let builder = {
        let mut b = tempfile::Builder::new();
        b.prefix("sol-fuzz-");
        b
    };
    if shm.is_dir() {
        if let Ok(dir) = builder.tempdir_in(shm) {
            return dir;
        }
    }
    builder.tempdir().expect("tempdir")
}

fn read(p: impl AsRef<Path>) -> Vec<u8> {
    std::fs::read(p.as_ref()).unwrap_or_else(|e| panic!("{}: {e}", p.as_ref().display()))
}

/// The first `n` lines of a file (large indexes are cut so each case stays fast).
fn head(p: impl AsRef<Path>, n: usize) -> Vec<u8> {
    let text = String::from_utf8(read(p)).expect("utf-8 seed");
    let mut s: String = text.lines().take(n).collect::<Vec<_>>().join("\n");
    s.push('\n');
    s.into_bytes()
}

fn symlink(src: &Path, dst: &Path) {
    std::os::unix::fs::symlink(src, dst).expect("symlink");
}

mod trajectories {
    use super::*;
    use sol_datasets::{Trajectory, TrajectoryFormat};

    fn check(
        seed: &[u8],
        e: &[Edit],
        name: &str,
        fmt: TrajectoryFormat,
    ) -> Result<(), TestCaseError> {
        let dir = scratch();
        let p = dir.path().join(name);
        std::fs::write(&p, apply(seed, e)).expect("write");
        names_file(Trajectory::load(&p, fmt), name)
    }

    #[test]
    fn tum() {
        let seed = head(shared().join("data/7scenes-redkitchen/groundtruth.txt"), 40);
        fuzz("tum_trajectory", cases(), |r| {
            check(&seed, &edits(r), "groundtruth.txt", TrajectoryFormat::Tum)
        });
    }

    #[test]
    fn kitti() {
        let seed = head(shared().join("data/kitti-odometry-07/poses/07.txt"), 40);
        fuzz("kitti_trajectory", cases(), |r| {
            check(&seed, &edits(r), "07.txt", TrajectoryFormat::Kitti)
        });
    }

    #[test]
    fn euroc() {
        let seed = b"#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []\n\
1403715273262142976,0.878612,2.142470,0.947262,0.060514,-0.828459,-0.058956,-0.553641\n\
1403715273267142912,0.878587,2.142472,0.947282,0.060518,-0.828444,-0.058943,-0.553664\n";
        fuzz("euroc_trajectory", cases(), |r| {
            check(seed, &edits(r), "data.csv", TrajectoryFormat::Euroc)
        });
    }
}

mod datasets {
    use super::*;
    use sol_datasets::{open_dataset, FrameSource, OpenOptions};

    /// Writes the first `lines` lines of each of `files` from `src` to `dst`, the `which`-th
    /// mutated by `e`.
    fn copy_mutated(
        src: &Path,
        dst: &Path,
        files: &[&str],
        lines: usize,
        which: usize,
        e: &[Edit],
    ) {
        for (k, f) in files.iter().enumerate() {
            let seed = head(src.join(f), lines);
            let bytes = if k == which { apply(&seed, e) } else { seed };
            std::fs::write(dst.join(f), bytes).expect("write");
        }
    }

    /// Opens `dir` as a dataset: a value, or an error naming a file inside `dir`.
    fn open_names_folder(dir: &Path, opts: &OpenOptions) -> Result<(), TestCaseError> {
        if let Err(err) = open_dataset(dir, opts) {
            let msg = err.to_string();
            prop_assert!(msg.contains(&dir.display().to_string()), "{msg}");
        }
        Ok(())
    }

    /// A 7-Scenes folder whose `which` file is mutated (images linked from ../shared).
    fn tum_case(which: usize, e: &[Edit]) -> Result<(), TestCaseError> {
        let src = shared().join("data/7scenes-redkitchen");
        let dir = scratch();
        let files = ["rgb.txt", "depth.txt", "associations.txt", "camera.toml"];
        copy_mutated(&src, dir.path(), &files, 12, which, e);
        symlink(&src.join("rgb"), &dir.path().join("rgb"));
        symlink(&src.join("depth"), &dir.path().join("depth"));
        let opts = OpenOptions {
            depth: true,
            ..Default::default()
        };
        match open_dataset(dir.path(), &opts) {
            Ok(mut s) => {
                let mut f = sol_datasets::Frame::default();
                let _ = s.read_next(&mut f);
            }
            Err(err) => {
                let msg = err.to_string();
                prop_assert!(msg.contains(&dir.path().display().to_string()), "{msg}");
            }
        }
        Ok(())
    }

    fn kitti_case(which: usize, e: &[Edit]) -> Result<(), TestCaseError> {
        let src = shared().join("data/kitti-odometry-07/sequences/07");
        let dir = scratch();
        let seq = dir.path().join("sequences/07");
        std::fs::create_dir_all(&seq).expect("mkdir");
        copy_mutated(&src, &seq, &["calib.txt", "times.txt"], 8, which, e);
        symlink(&src.join("image_0"), &seq.join("image_0"));
        open_names_folder(dir.path(), &OpenOptions::default())
    }

    fn euroc_case(which: usize, e: &[Edit]) -> Result<(), TestCaseError> {
        let src = shared().join("data/euroc-v101-micro/mav0/cam0");
        let dir = scratch();
        let cam = dir.path().join("mav0/cam0");
        std::fs::create_dir_all(&cam).expect("mkdir");
        copy_mutated(&src, &cam, &["data.csv", "sensor.yaml"], 40, which, e);
        symlink(&src.join("data"), &cam.join("data"));
        open_names_folder(dir.path(), &OpenOptions::default())
    }

    #[test]
    fn tum_folder() {
        fuzz("tum_folder", cases(), |r| {
            let which = r.random_range(0..4);
            tum_case(which, &edits(r))
        });
    }

    #[test]
    fn kitti_folder() {
        fuzz("kitti_folder", cases(), |r| {
            let which = r.random_range(0..2);
            kitti_case(which, &edits(r))
        });
    }

    #[test]
    fn euroc_folder() {
        fuzz("euroc_folder", cases(), |r| {
            let which = r.random_range(0..2);
            euroc_case(which, &edits(r))
        });
    }
}

mod files {
    use super::*;

    /// A valid little-endian f32 `.npy` of shape (3, 4), version 1.0.
    fn npy_seed() -> Vec<u8> {
        let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (3, 4), }";
        let mut h = header.to_string();
        while !(10 + h.len() + 1).is_multiple_of(64) {
            h.push(' ');
        }
        h.push('\n');
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(h.len() as u16).to_le_bytes());
        b.extend_from_slice(h.as_bytes());
        for i in 0..12 {
            b.extend_from_slice(&(i as f32).to_le_bytes());
        }
        b
    }

    #[test]
    fn npy() {
        let seed = npy_seed();
        fuzz("npy", cases(), |r| {
            let mut out = Vec::new();
            let b = apply(&seed, &edits(r));
            if let Ok(shape) = sol_datasets::npy::parse_npy_f32(&b, &mut out) {
                prop_assert!(
                    out.len() == shape.rows * shape.cols,
                    "shape {shape:?} but {} values",
                    out.len()
                );
            }
            Ok(())
        });
    }

    #[test]
    fn run_config() {
        fuzz("run_config", cases(), |r| {
            let name = ["7scenes.toml", "kitti07.toml", "7scenes-rgbd.toml"][r.random_range(0..3)];
            let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../config")
                .join(name);
            let text = String::from_utf8_lossy(&apply(&read(&p), &edits(r))).into_owned();
            names_file(
                sol_config::SolConfig::from_toml_str(&text, Path::new(name)),
                name,
            )
        });
    }

    #[test]
    fn sensor_yaml() {
        let p = shared().join("data/euroc-v101-micro/mav0/cam0/sensor.yaml");
        let seed = read(&p);
        fuzz("sensor_yaml", cases(), |r| {
            let text = String::from_utf8_lossy(&apply(&seed, &edits(r))).into_owned();
            let res = sol_datasets::euroc::parse_sensor_yaml(&text, Path::new("sensor.yaml"));
            names_file(res, "sensor.yaml")
        });
    }

    #[test]
    fn images() {
        let depth = read(first_file(&shared().join("data/7scenes-redkitchen/depth")));
        let colour = read(first_file(&shared().join("data/7scenes-redkitchen/rgb")));
        fuzz("images", cases(), |r| {
            let png = r.random_bool(0.5);
            let dir = scratch();
            let name = if png { "d.png" } else { "c.jpg" };
            let p = dir.path().join(name);
            let seed = if png { &depth } else { &colour };
            std::fs::write(&p, apply(seed, &edits(r))).expect("write");
            let mut dec = sol_datasets::Decoder::default();
            if png {
                let mut out = Vec::new();
                let res = dec.decode_depth_png(&p, 1000.0, &mut out);
                names_file(res.map_err(|m| format!("{}: {m}", p.display())), name)
            } else {
                let mut out = Vec::new();
                let res = dec.decode_image(&p, sol_datasets::OutputFormat::Rgb8, &mut out);
                names_file(res.map_err(|m| format!("{}: {m}", p.display())), name)
            }
        });
    }

    #[test]
    fn pipe_source() {
        let alphabet = b"0123456789x@:abcdefgrby/.-";
        fuzz("pipe_source", cases(), |r| {
            let n = r.random_range(0..24);
            let tail: String = (0..n)
                .map(|_| alphabet[r.random_range(0..alphabet.len())] as char)
                .collect();
            let _ = sol_datasets::pipe::PipeSpec::parse(&format!("pipe:{tail}"));
            Ok(())
        });
    }

    fn first_file(dir: &Path) -> PathBuf {
        let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
            .expect("read_dir")
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        v.sort();
        v.into_iter().next().expect("a file")
    }
}

mod network {
    use super::*;

    /// Each case loads the weights (a few MB): a quarter of the cases of the text parsers,
    /// and only number edits (byte noise in a 300 KB JSON only tests the JSON lexer).
    #[test]
    fn fastdepth_graph_json() {
        let src = shared().join("models/fastdepth-nyu-224");
        let seed = read(src.join("graph.json"));
        fuzz("fastdepth_graph_json", (cases() / 4).max(8), |r| {
            let dir = scratch();
            std::fs::write(
                dir.path().join("graph.json"),
                apply(&seed, &number_edits(r)),
            )
            .expect("write");
            symlink(
                &src.join("weights.safetensors"),
                &dir.path().join("weights.safetensors"),
            );
            // A mutated tensor index is reported against the weights file it is missing from.
            match sol_networks::DepthNet::load_dir(dir.path(), None, 1) {
                Ok(_) => Ok(()),
                Err(e) => {
                    let msg = e.to_string();
                    prop_assert!(
                        msg.contains("graph.json") || msg.contains("weights.safetensors"),
                        "error names neither model file: {msg}"
                    );
                    Ok(())
                }
            }
        });
    }
}

/// The harness itself: a parser that panics on some input fails the test, naming the case.
#[test]
#[should_panic(expected = "panicked; input kept at")]
fn a_panicking_parser_fails_the_harness() {
    fuzz("self_check", 50, |r| {
        let b = apply(b"1,2,3\n", &edits(r));
        if b.contains(&b'-') {
            panic!("a parser that cannot take a minus sign");
        }
        Ok(())
    });
}
