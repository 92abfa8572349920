//! `--guard-diag`: the regression guard's per-pair scores beside ground truth.
//!
//! At every guard check, each held-out pair gets one row in `guard_pairs.csv` per refiner
//! state (candidate, accepted, frozen): the guard's own scores (sparse depth error at the
//! pair's triangulated points, self-supervised loss) and the same state's depth on the
//! pair's keyframe judged against the dataset depth, over the whole image (AbsRel, median
//! scaling, as `frames.csv`) and at the triangulated points only. Each row also says how
//! accurate the triangulated points themselves are (their median-scaled AbsRel against the
//! dataset depth). Ground truth is read only here, never by the guard.

use crate::net::infer;
use anyhow::Result;
use sol_adapt::guard::GuardReport;
use sol_adapt::{sparse_rel_error, RegressionGuard, SparseDepth};
use sol_metrics::depth::{DepthEvaluator, DepthOptions};
use sol_metrics::depth_eval::resample_depth;
use sol_networks::DepthNet;
use std::collections::HashMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// The diagnostic's state: the dataset depth of held-out keyframes and the csv.
pub struct GuardDiag {
    gt: HashMap<u64, Vec<f32>>,
    csv: BufWriter<File>,
    eval: DepthEvaluator,
    up: Vec<f32>,
    scratch: Vec<f64>,
    depths: HashMap<u64, [Vec<f32>; 3]>,
}

/// One held-out pair as the check saw it.
struct Pair {
    seq_t: u64,
    seq_s: u64,
    sparse: Vec<SparseDepth>,
    scores: [sol_adapt::adapter::Validation; 3],
}

impl GuardDiag {
    /// Writes `guard_pairs.csv` into `dir`.
    pub fn create(dir: &Path) -> Result<Self> {
        let mut csv = BufWriter::new(File::create(dir.join("guard_pairs.csv"))?);
        writeln!(
            csv,
            "step,decision,seq_t,seq_s,points,state,sparse_rel,loss,photometric,gt_abs_rel,gt_abs_rel_at_points,points_abs_rel"
        )?;
        Ok(Self {
            gt: HashMap::new(),
            csv,
            eval: DepthEvaluator::default(),
            up: Vec::new(),
            scratch: Vec::new(),
            depths: HashMap::new(),
        })
    }

    /// Keeps the dataset depth of a keyframe that was held out.
    pub fn held_out(&mut self, seq: u64, gt: &[f32]) {
        self.gt.insert(seq, gt.to_vec());
    }

    /// Before a check: each held-out keyframe's depth under the three states the check will
    /// compare (the candidate = `vars` now, the accepted and the frozen state).
    pub fn prepare(
        &mut self,
        guard: &mut RegressionGuard,
        vars: &[candle_core::Var],
        net: &DepthNet,
        frozen: &DepthNet,
        (h, w): (usize, usize),
    ) -> Result<()> {
        let images: Vec<(u64, Vec<f32>)> = guard
            .held_scores()
            .map(|(s, _)| (s.seq_t, s.image_t.clone()))
            .collect();
        self.gt.retain(|seq, _| images.iter().any(|p| p.0 == *seq));
        self.depths.clear();
        for (seq, image) in &images {
            let cand = infer(net, image, h, w)?;
            let acc = guard.with_accepted(vars, || infer(net, image, h, w))??;
            let froz = infer(frozen, image, h, w)?;
            self.depths.insert(*seq, [cand, acc, froz]);
        }
        Ok(())
    }

    /// After the check: its rows (scores from the check, depths from [`GuardDiag::prepare`]).
    pub fn check(
        &mut self,
        report: &GuardReport,
        guard: &RegressionGuard,
        (h, w): (usize, usize),
        (fw, fh): (usize, usize),
    ) -> Result<()> {
        let pairs: Vec<Pair> = guard
            .held_scores()
            .map(|(s, scores)| Pair {
                seq_t: s.seq_t,
                seq_s: s.seq_s,
                sparse: s.sparse.clone(),
                scores,
            })
            .collect();
        let decision = sol_adapt::monitor::decision_name(report.decision);
        for p in &pairs {
            let (Some(gt), Some(depths)) = (self.gt.get(&p.seq_t), self.depths.get(&p.seq_t))
            else {
                continue;
            };
            // The triangulated points with the dataset depth at their pixel in place of theirs.
            let at_gt: Vec<SparseDepth> = p
                .sparse
                .iter()
                .filter_map(|q| {
                    let (x, y) = ((q.index as usize % w), (q.index as usize / w));
                    let fx = (((x as f64 + 0.5) * fw as f64 / w as f64) - 0.5).round() as usize;
                    let fy = (((y as f64 + 0.5) * fh as f64 / h as f64) - 0.5).round() as usize;
                    let g = *gt.get(fy.min(fh - 1) * fw + fx.min(fw - 1))?;
                    (g > 0.1 && g < 10.0).then_some(SparseDepth {
                        index: q.index,
                        depth: g,
                    })
                })
                .collect();
            // How right the points are: their own depth as a "prediction" of the dataset's.
            let mut own = vec![0f32; h * w];
            for q in &p.sparse {
                if let Some(d) = own.get_mut(q.index as usize) {
                    *d = q.depth;
                }
            }
            let points_abs_rel = sparse_rel_error(&own, &at_gt, 5, &mut self.scratch);
            for (k, name) in ["candidate", "accepted", "frozen"].into_iter().enumerate() {
                let depth = &depths[k];
                resample_depth(depth, w, h, &mut self.up, fw, fh);
                let img = self
                    .eval
                    .evaluate(gt, &self.up, fw, fh, &DepthOptions::default())
                    .map(|r| r.metrics.abs_rel);
                let at_points = sparse_rel_error(depth, &at_gt, 5, &mut self.scratch);
                let f = |x: Option<f64>| x.map_or(String::new(), |x| format!("{x:.5}"));
                writeln!(
                    self.csv,
                    "{},{decision},{},{},{},{name},{:.5},{:.5},{:.5},{},{},{}",
                    report.step,
                    p.seq_t,
                    p.seq_s,
                    p.sparse.len(),
                    p.scores[k].sparse_rel,
                    p.scores[k].loss,
                    p.scores[k].photometric,
                    f(img),
                    f(at_points),
                    f(points_abs_rel),
                )?;
            }
        }
        self.csv.flush()?;
        Ok(())
    }
}
