//! Latency statistics: a log-bucketed histogram with a fixed bucket array (no allocation per
//! record, ~3 % relative resolution) and its serialisable snapshot / summary.

use serde::{Deserialize, Serialize};

const SUB_BITS: u32 = 4;
const SUB: usize = 1 << SUB_BITS;
/// Buckets: 16 linear (0..16 ns) then 16 sub-buckets for each power of two up to 2^63.
const BUCKETS: usize = SUB + (64 - SUB_BITS as usize) * SUB;

/// Histogram of nanosecond values, log-bucketed.
#[derive(Clone)]
pub struct LatencyHistogram {
    counts: Box<[u64; BUCKETS]>,
    count: u64,
    sum_ns: u128,
    min_ns: u64,
    max_ns: u64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for LatencyHistogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "LatencyHistogram({:?})", self.summary())
    }
}

fn bucket_of(v: u64) -> usize {
    if v < SUB as u64 {
        return v as usize;
    }
    let e = 63 - v.leading_zeros(); // >= SUB_BITS
    let sub = ((v >> (e - SUB_BITS)) as usize) & (SUB - 1);
    (e - SUB_BITS + 1) as usize * SUB + sub
}

fn bucket_bounds(i: usize) -> (u64, u64) {
    if i < SUB {
        return (i as u64, i as u64);
    }
    let e = (i / SUB) as u32 + SUB_BITS - 1;
    let sub = (i % SUB) as u64;
    let lo = (SUB as u64 + sub) << (e - SUB_BITS);
    let width = 1u64 << (e - SUB_BITS);
    (lo, lo.saturating_add(width - 1))
}

impl LatencyHistogram {
    /// An empty histogram (one 7.8 KiB allocation, none afterwards).
    pub fn new() -> Self {
        Self {
            counts: Box::new([0; BUCKETS]),
            count: 0,
            sum_ns: 0,
            min_ns: u64::MAX,
            max_ns: 0,
        }
    }

    /// Records one value in nanoseconds.
    pub fn record(&mut self, ns: u64) {
        self.counts[bucket_of(ns)] += 1;
        self.count += 1;
        self.sum_ns += ns as u128;
        self.min_ns = self.min_ns.min(ns);
        self.max_ns = self.max_ns.max(ns);
    }

    /// Number of recorded values.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Largest recorded value (0 if empty).
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// The value at quantile `q` in `[0, 1]` (bucket midpoint, clamped to min/max; 0 if empty).
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let target = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut acc = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            acc += c;
            if acc >= target {
                let (lo, hi) = bucket_bounds(i);
                return (lo / 2 + hi / 2).clamp(self.min_ns, self.max_ns);
            }
        }
        self.max_ns
    }

    /// Counts per fixed bucket: `counts[i]` values ≤ `edges_ns[i]` (and above the edge
    /// before), the last entry those above every edge (`edges_ns.len() + 1` entries; edges
    /// ascending). A value is placed by the lower bound of its log bucket (~3 % resolution:
    /// a value up to 3 % above an edge may count at or below it).
    pub fn counts_by_edges(&self, edges_ns: &[u64]) -> Vec<u64> {
        let mut out = vec![0; edges_ns.len() + 1];
        for (i, &c) in self.counts.iter().enumerate().filter(|(_, &c)| c > 0) {
            let (lo, _) = bucket_bounds(i);
            let slot = edges_ns.partition_point(|&e| e < lo);
            out[slot] += c;
        }
        out
    }

    /// Adds all values of `other`.
    pub fn merge(&mut self, other: &LatencyHistogram) {
        for (a, b) in self.counts.iter_mut().zip(other.counts.iter()) {
            *a += b;
        }
        self.count += other.count;
        self.sum_ns += other.sum_ns;
        self.min_ns = self.min_ns.min(other.min_ns);
        self.max_ns = self.max_ns.max(other.max_ns);
    }

    /// Percentile summary in microseconds.
    pub fn summary(&self) -> LatencySummary {
        let us = |ns: u64| ns as f64 / 1e3;
        LatencySummary {
            count: self.count,
            mean_us: if self.count == 0 {
                0.0
            } else {
                self.sum_ns as f64 / self.count as f64 / 1e3
            },
            p50_us: us(self.quantile_ns(0.5)),
            p90_us: us(self.quantile_ns(0.9)),
            p99_us: us(self.quantile_ns(0.99)),
            max_us: us(self.max_ns),
        }
    }

    /// A sparse, serialisable copy (non-empty buckets only).
    pub fn snapshot(&self) -> HistogramSnapshot {
        HistogramSnapshot {
            count: self.count,
            sum_ns: self.sum_ns as f64,
            min_ns: if self.count == 0 { 0 } else { self.min_ns },
            max_ns: self.max_ns,
            buckets: self
                .counts
                .iter()
                .enumerate()
                .filter(|(_, &c)| c > 0)
                .map(|(i, &c)| (i as u32, c))
                .collect(),
        }
    }

    /// Rebuilds a histogram from a snapshot (out-of-range buckets are ignored).
    pub fn from_snapshot(s: &HistogramSnapshot) -> Self {
        let mut h = Self::new();
        for &(i, c) in &s.buckets {
            if let Some(slot) = h.counts.get_mut(i as usize) {
                *slot += c;
            }
        }
        h.count = s.count;
        h.sum_ns = s.sum_ns as u128;
        h.min_ns = if s.count == 0 { u64::MAX } else { s.min_ns };
        h.max_ns = s.max_ns;
        h
    }
}

/// Serialisable sparse histogram, as written into `stats/<service>.json`.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct HistogramSnapshot {
    /// Number of values.
    pub count: u64,
    /// Sum of values, ns.
    pub sum_ns: f64,
    /// Smallest value, ns.
    pub min_ns: u64,
    /// Largest value, ns.
    pub max_ns: u64,
    /// `(bucket index, count)` of the non-empty buckets.
    pub buckets: Vec<(u32, u64)>,
}

/// Percentiles of a latency distribution, microseconds.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq)]
pub struct LatencySummary {
    /// Number of values.
    pub count: u64,
    /// Mean.
    pub mean_us: f64,
    /// Median.
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// Maximum.
    pub max_us: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_monotonic_and_cover_values() {
        for v in [
            0u64,
            1,
            15,
            16,
            17,
            31,
            32,
            1000,
            123_456,
            u64::MAX / 3,
            u64::MAX,
        ] {
            let (lo, hi) = bucket_bounds(bucket_of(v));
            assert!(lo <= v && v <= hi, "{v} not in [{lo},{hi}]");
        }
        let mut last = 0;
        for v in (0..100_000u64).step_by(7) {
            let b = bucket_of(v);
            assert!(b >= last);
            last = b;
        }
        assert!(bucket_of(u64::MAX) < BUCKETS);
    }

    #[test]
    fn quantiles_within_resolution() {
        let mut h = LatencyHistogram::new();
        for v in 1..=10_000u64 {
            h.record(v * 1000);
        }
        let p50 = h.quantile_ns(0.5) as f64;
        let p99 = h.quantile_ns(0.99) as f64;
        assert!((p50 / 5_000_000.0 - 1.0).abs() < 0.04, "{p50}");
        assert!((p99 / 9_900_000.0 - 1.0).abs() < 0.04, "{p99}");
        assert_eq!(h.max_ns(), 10_000_000);
        let s = h.summary();
        assert!((s.mean_us - 5000.5).abs() < 1e-6);
    }

    #[test]
    fn snapshot_round_trip_and_merge() {
        let mut a = LatencyHistogram::new();
        let mut b = LatencyHistogram::new();
        for v in 0..100 {
            a.record(v * 10);
            b.record(v * 1000);
        }
        let a2 = LatencyHistogram::from_snapshot(&a.snapshot());
        assert_eq!(a2.summary(), a.summary());
        a.merge(&b);
        assert_eq!(a.count(), 200);
        assert_eq!(a.max_ns(), 99_000);
        assert_eq!(LatencyHistogram::new().quantile_ns(0.5), 0);
    }

    #[test]
    fn counts_by_edges_places_values_between_edges() {
        let mut h = LatencyHistogram::new();
        for v in [500u64, 1_000, 1_900, 5_000, 50_000, 1_000_000] {
            h.record(v);
        }
        // <= 1 us, <= 2 us, <= 10 us, above.
        let c = h.counts_by_edges(&[1_000, 2_000, 10_000]);
        assert_eq!(c, vec![2, 1, 1, 2]);
        assert_eq!(c.iter().sum::<u64>(), h.count());
    }
}

/// A histogram shared with the service runtime, which writes it into the stats file under its
/// name (see [`histogram`]).
pub type SharedHistogram = registry::Shared;

/// A process-wide histogram named `name` (e.g. `glass_to_pose`, `tracking_time`): record into
/// it (no allocation per record) and `ServiceContext::write_stats` reports it beside the topic
/// latencies. Each call registers a new histogram; call it once per name.
pub fn histogram(name: &str) -> SharedHistogram {
    registry::register(name)
}

/// Process-wide registry of the subscribers' latency histograms and the publishers' sent
/// counts, so the service runtime can report per-topic latency and delivery without each
/// service wiring it.
pub mod registry {
    use super::LatencyHistogram;
    use std::collections::BTreeMap;
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::sync::{Arc, Mutex};

    /// A histogram shared between a subscriber and the registry.
    pub type Shared = Arc<Mutex<LatencyHistogram>>;

    static REGISTRY: Mutex<Vec<(String, Shared)>> = Mutex::new(Vec::new());
    static SENT: Mutex<Vec<(String, Arc<AtomicU64>)>> = Mutex::new(Vec::new());

    /// Registers a new histogram for `topic` (full service name) and returns it.
    pub(crate) fn register(topic: &str) -> Shared {
        let h: Shared = Arc::new(Mutex::new(LatencyHistogram::new()));
        if let Ok(mut r) = REGISTRY.lock() {
            r.push((topic.to_string(), h.clone()));
        }
        h
    }

    /// Registers the sent counter of a new publisher on `topic` (full service name).
    pub(crate) fn register_sent(topic: &str) -> Arc<AtomicU64> {
        let c = Arc::new(AtomicU64::new(0));
        if let Ok(mut r) = SENT.lock() {
            r.push((topic.to_string(), c.clone()));
        }
        c
    }

    /// `sol/<run_id>/camera/frames` -> `camera/frames`; a plain name stays as it is.
    fn short(topic: &str) -> String {
        topic.splitn(3, '/').nth(2).unwrap_or(topic).to_string()
    }

    /// Merged histograms per topic, the topic shortened to the part after `sol/<run_id>/`.
    pub fn snapshot() -> BTreeMap<String, LatencyHistogram> {
        let mut out: BTreeMap<String, LatencyHistogram> = BTreeMap::new();
        if let Ok(r) = REGISTRY.lock() {
            for (topic, h) in r.iter() {
                if let Ok(h) = h.lock() {
                    if h.count() > 0 {
                        out.entry(short(topic)).or_default().merge(&h);
                    }
                }
            }
        }
        out
    }

    /// Samples sent per topic by this process's publishers (short topic names).
    pub fn sent() -> BTreeMap<String, u64> {
        let mut out: BTreeMap<String, u64> = BTreeMap::new();
        if let Ok(r) = SENT.lock() {
            for (topic, c) in r.iter() {
                *out.entry(short(topic)).or_insert(0) += c.load(Ordering::Relaxed);
            }
        }
        out
    }
}
