//! Dense solves that sol's SLAM does, with nalgebra (what sol uses) beside faer (the named peer).
//!
//! Local BA (`sol_slam::optim::local_ba`) eliminates the points with the Schur complement and
//! solves the reduced camera system, a dense symmetric positive definite 6m × 6m matrix where m
//! is the number of free keyframes (sol: the new keyframe and its `local_ba_keyframes` = 4 best
//! covisible ones, so m ≤ 5, n ≤ 30; ORB-SLAM3's local window of 20 gives n = 120). Pose-only
//! optimisation and EPnP solve 6 × 6 systems, and Umeyama alignment takes the SVD of a 3 × 3
//! covariance. This benchmark times each with both libraries on the same matrices, interleaved,
//! and checks both give the same answer.

use std::hint::black_box;
use std::time::Instant;

use faer::linalg::solvers::Solve;

/// A random symmetric positive definite n × n matrix A = JᵀJ + n·I, and a right-hand side.
fn spd_system(n: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let rows = 2 * n;
    let j: Vec<f64> = (0..rows * n).map(|_| next()).collect();
    let mut a = vec![0.0; n * n];
    for r in 0..n {
        for c in 0..n {
            let mut s = 0.0;
            for k in 0..rows {
                s += j[k * n + r] * j[k * n + c];
            }
            a[r * n + c] = s + if r == c { n as f64 } else { 0.0 };
        }
    }
    let b = (0..n).map(|_| next()).collect();
    (a, b)
}

/// Median of per-call nanoseconds over `reps` calls of `f`, repeated in 7 rounds.
fn time_ns(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut rounds: Vec<f64> = (0..7)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..reps {
                f();
            }
            t.elapsed().as_nanos() as f64 / reps as f64
        })
        .collect();
    rounds.sort_by(f64::total_cmp);
    rounds[3]
}

fn cholesky_row(n: usize) {
    let (a, b) = spd_system(n, n as u64);
    let na = nalgebra::DMatrix::from_row_slice(n, n, &a);
    let nb = nalgebra::DVector::from_column_slice(&b);
    let fa = faer::Mat::from_fn(n, n, |r, c| a[r * n + c]);
    let fb = faer::Mat::from_fn(n, 1, |r, _| b[r]);
    // Same answer from both.
    let Some(chol) = na.clone().cholesky() else {
        eprintln!("n = {n}: nalgebra Cholesky failed");
        return;
    };
    let x_na = chol.solve(&nb);
    let Ok(llt) = fa.llt(faer::Side::Lower) else {
        eprintln!("n = {n}: faer LLT failed");
        return;
    };
    let x_fa = llt.solve(&fb);
    let diff = (0..n)
        .map(|i| (x_na[i] - x_fa[(i, 0)]).abs())
        .fold(0.0, f64::max);
    let reps = (200_000 / (n * n)).max(20);
    // Interleave the two libraries round by round so load hits both alike.
    let mut t_na = Vec::new();
    let mut t_fa = Vec::new();
    for _ in 0..3 {
        t_na.push(time_ns(reps, || {
            let m = black_box(&na).clone();
            if let Some(c) = m.cholesky() {
                black_box(c.solve(black_box(&nb)));
            }
        }));
        t_fa.push(time_ns(reps, || {
            if let Ok(c) = black_box(&fa).llt(faer::Side::Lower) {
                black_box(c.solve(black_box(&fb)));
            }
        }));
    }
    t_na.sort_by(f64::total_cmp);
    t_fa.sort_by(f64::total_cmp);
    println!(
        "cholesky+solve n={n:<4} nalgebra {:>10.0} ns   faer {:>10.0} ns   faer/nalgebra {:>5.2}   max|dx| {diff:.1e}",
        t_na[1],
        t_fa[1],
        t_fa[1] / t_na[1]
    );
}

fn small_rows() {
    let (a, b) = spd_system(6, 6);
    let na6 = nalgebra::Matrix6::from_row_slice(&a);
    let nb6 = nalgebra::Vector6::from_column_slice(&b);
    let fa6 = faer::Mat::from_fn(6, 6, |r, c| a[r * 6 + c]);
    let fb6 = faer::Mat::from_fn(6, 1, |r, _| b[r]);
    let t_na = time_ns(200_000, || {
        if let Some(c) = black_box(na6).cholesky() {
            black_box(c.solve(black_box(&nb6)));
        }
    });
    let t_fa = time_ns(200_000, || {
        if let Ok(c) = black_box(&fa6).llt(faer::Side::Lower) {
            black_box(c.solve(black_box(&fb6)));
        }
    });
    println!(
        "cholesky+solve 6x6 fixed   nalgebra {t_na:>10.0} ns   faer {t_fa:>10.0} ns   faer/nalgebra {:>5.2}",
        t_fa / t_na
    );
    let cov = [0.9, 0.1, -0.3, 0.2, 1.1, 0.05, -0.1, 0.4, 0.7];
    let n3 = nalgebra::Matrix3::from_row_slice(&cov);
    let f3 = faer::Mat::from_fn(3, 3, |r, c| cov[r * 3 + c]);
    let t_na = time_ns(200_000, || {
        black_box(black_box(n3).svd(true, true));
    });
    let t_fa = time_ns(200_000, || {
        black_box(black_box(&f3).svd().ok());
    });
    println!(
        "svd 3x3 (Umeyama)          nalgebra {t_na:>10.0} ns   faer {t_fa:>10.0} ns   faer/nalgebra {:>5.2}",
        t_fa / t_na
    );
}

fn main() {
    println!(
        "dense solves of sol's SLAM: nalgebra (sol) vs faer (peer), one thread, median ns per call"
    );
    small_rows();
    for n in [12, 30, 60, 120, 240] {
        cholesky_row(n);
    }
}
