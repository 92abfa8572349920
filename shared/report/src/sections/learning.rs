//! The learner: loss curve with its EMA, the guard's validation losses, and markers at the
//! stop step, the roll-backs and the learner's restarts.

use super::{cell, Inputs};
use crate::page::Page;
use crate::run_dir::{at, num};
use crate::svg::{Marker, Plot, Series, Style, PALETTE};

/// Writes the learning section.
pub fn learning(inp: &Inputs, page: &mut Page) {
    page.section("learning", "Learning");
    let run = inp.run;
    if run.loss.is_empty() {
        page.note(&format!(
            "No loss curve: {}/loss.csv has no steps (a run with --no-adapt, or the learner \
             never got a batch).",
            run.path.display()
        ));
        return;
    }
    let x = |i: usize| (i + 1) as f64;
    let pick = |f: fn(&crate::run_dir::LossRow) -> f64| -> Vec<(f64, f64)> {
        run.loss
            .iter()
            .enumerate()
            .map(|(i, r)| (x(i), f(r)))
            .collect()
    };
    let mut markers = Vec::new();
    let stop = num(&run.report, "learning.stopped_at_step");
    for (i, r) in run.loss.iter().enumerate() {
        if i > 0 && r.step < run.loss[i - 1].step {
            markers.push(Marker {
                x: x(i),
                label: "learner restarted".into(),
                color: "#555555".into(),
            });
        }
        match r.guard.as_str() {
            "rolled_back" | "rolled_back_to_frozen" => markers.push(Marker {
                x: x(i),
                label: r.guard.replace('_', " "),
                color: "#d55e00".into(),
            }),
            "accepted" => markers.push(Marker {
                x: x(i),
                label: "accepted".into(),
                color: "#009e73".into(),
            }),
            _ => {}
        }
        if stop.is_some_and(|s| s as u64 == r.step) {
            markers.push(Marker {
                x: x(i),
                label: format!("stop rule (step {})", r.step),
                color: "#000000".into(),
            });
        }
    }
    type Column = fn(&crate::run_dir::LossRow) -> f64;
    let columns: [(&str, usize, Column, Style); 5] = [
        ("loss", 0, |r| r.total, Style::Line),
        ("EMA 0.6", 1, |r| r.ema, Style::Line),
        ("val candidate", 2, |r| r.val_candidate, Style::Points),
        ("val accepted", 3, |r| r.val_accepted, Style::Points),
        ("val frozen", 6, |r| r.val_frozen, Style::Points),
    ];
    let series = columns
        .iter()
        .map(|&(name, color, f, style)| Series {
            name: name.into(),
            color: PALETTE[color].into(),
            points: pick(f),
            style,
        })
        .collect();
    page.chart(
        "loss",
        Plot {
            id: "loss".into(),
            title: "Training loss per learning step".into(),
            x_label: "learning step (loss.csv row; a restart resumes from the checkpoint)".into(),
            y_label: "loss".into(),
            height: 320.0,
            series,
            markers,
            ..Default::default()
        }
        .render(),
    );
    let r = &run.report;
    let reasons = at(r, "learning.gate.gated_by_reason")
        .and_then(|v| v.as_object())
        .map(|o| {
            o.iter()
                .filter(|(_, v)| v.as_f64().is_some_and(|n| n > 0.0))
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .unwrap_or_default();
    page.table(
        &["", "value"],
        &[
            vec!["steps (loss.csv rows)".into(), run.loss.len().to_string()],
            vec![
                "stop rule fired at step".into(),
                stop.map(|s| format!("{s:.0}"))
                    .unwrap_or_else(|| "never".into()),
            ],
            vec![
                "keyframe pairs passed / gated".into(),
                format!(
                    "{} / {}",
                    cell(num(r, "learning.gate.passed"), 0),
                    cell(num(r, "learning.gate.gated"), 0)
                ),
            ],
            vec!["gated by reason".into(), reasons],
            vec![
                "guard checks / accepted / rolled back / to frozen".into(),
                format!(
                    "{} / {} / {} / {}",
                    cell(num(r, "learning.guard.checks"), 0),
                    cell(num(r, "learning.guard.accepted"), 0),
                    cell(num(r, "learning.guard.rolled_back"), 0),
                    cell(num(r, "learning.guard.rolled_back_to_frozen"), 0)
                ),
            ],
        ],
    );
}
