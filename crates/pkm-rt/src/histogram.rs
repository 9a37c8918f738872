//! A fixed-size logarithmic histogram of durations (ns): recording is a few integer
//! operations and never allocates, so it can run inside the loop.
//!
//! Values below 64 ns have exact buckets; above, every power of two is split into 32 linear
//! sub-buckets, so a bucket spans at most 1/32 (3.1 %) of its value. Percentiles are reported
//! as the upper edge of their bucket (conservative), clamped to the exact maximum.

use serde::{Deserialize, Serialize};

const SUB_BITS: u32 = 5;
const SUB: usize = 1 << SUB_BITS;
const LINEAR: usize = 64;
/// Number of buckets.
const BUCKETS: usize = LINEAR + (64 - 6) * SUB;

/// Edges (µs) of the coarse histogram in reports.
pub const REPORT_EDGES_US: [f64; 16] = [
    1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1_000.0, 2_000.0, 5_000.0, 10_000.0, 20_000.0, 50_000.0,
    100_000.0,
];

/// A log-bucketed histogram of nanosecond values.
#[derive(Clone)]
pub struct LogHistogram {
    counts: Box<[u64; BUCKETS]>,
    count: u64,
    sum: u128,
    min: u64,
    max: u64,
}

impl std::fmt::Debug for LogHistogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogHistogram")
            .field("count", &self.count)
            .field("min", &self.min)
            .field("max", &self.max)
            .finish()
    }
}

impl Default for LogHistogram {
    fn default() -> Self {
        Self::new()
    }
}

#[inline(always)]
fn index(v: u64) -> usize {
    if v < LINEAR as u64 {
        v as usize
    } else {
        let e = 63 - v.leading_zeros(); // ≥ 6
        let sub = ((v >> (e - SUB_BITS)) as usize) & (SUB - 1);
        LINEAR + (e as usize - 6) * SUB + sub
    }
}

/// `[low, high)` of bucket `i`.
fn bounds(i: usize) -> (u64, u64) {
    if i < LINEAR {
        (i as u64, i as u64 + 1)
    } else {
        let e = ((i - LINEAR) / SUB + 6) as u32;
        let sub = ((i - LINEAR) % SUB) as u64;
        let w = 1u64 << (e - SUB_BITS);
        let low = (1u64 << e) + sub * w;
        (low, low.saturating_add(w))
    }
}

impl LogHistogram {
    /// An empty histogram (allocates its buckets once).
    pub fn new() -> Self {
        Self {
            counts: Box::new([0; BUCKETS]),
            count: 0,
            sum: 0,
            min: u64::MAX,
            max: 0,
        }
    }

    /// Records one value (ns).
    #[inline(always)]
    pub fn record(&mut self, v: u64) {
        self.counts[index(v)] += 1;
        self.count += 1;
        self.sum += v as u128;
        if v < self.min {
            self.min = v;
        }
        if v > self.max {
            self.max = v;
        }
    }

    /// Number of values.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Largest value (0 if empty).
    pub fn max(&self) -> u64 {
        self.max
    }

    /// The `q`-quantile (0 < q ≤ 1), as the upper edge of its bucket clamped to the maximum;
    /// 0 if empty.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut cum = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            cum += c;
            if cum >= rank {
                let (_, hi) = bounds(i);
                return (hi - 1).min(self.max).max(self.min);
            }
        }
        self.max
    }

    /// Number of values ≥ `threshold` ns (exact when the threshold is a bucket edge, otherwise
    /// to within one bucket).
    pub fn count_at_least(&self, threshold: u64) -> u64 {
        let i0 = index(threshold);
        self.counts[i0..].iter().sum()
    }

    /// Clears all counts.
    pub fn reset(&mut self) {
        self.counts.fill(0);
        self.count = 0;
        self.sum = 0;
        self.min = u64::MAX;
        self.max = 0;
    }

    /// The summary for reports (µs).
    pub fn summary(&self) -> HistogramSummary {
        let us = |ns: u64| ns as f64 / 1_000.0;
        let mut bins = Vec::new();
        let mut edge_i = 0;
        let mut acc = 0u64;
        for (i, &c) in self.counts.iter().enumerate() {
            let (lo, _) = bounds(i);
            while edge_i < REPORT_EDGES_US.len() && lo as f64 >= REPORT_EDGES_US[edge_i] * 1_000.0 {
                bins.push(Bin {
                    below_us: Some(REPORT_EDGES_US[edge_i]),
                    count: acc,
                });
                acc = 0;
                edge_i += 1;
            }
            acc += c;
        }
        while edge_i < REPORT_EDGES_US.len() {
            bins.push(Bin {
                below_us: Some(REPORT_EDGES_US[edge_i]),
                count: acc,
            });
            acc = 0;
            edge_i += 1;
        }
        bins.push(Bin {
            below_us: None,
            count: acc,
        });
        // drop empty bins at both ends for readability
        let first = bins.iter().position(|b| b.count > 0).unwrap_or(0);
        let last = bins.iter().rposition(|b| b.count > 0).unwrap_or(0);
        let bins = if self.count == 0 {
            Vec::new()
        } else {
            bins[first..=last].to_vec()
        };
        HistogramSummary {
            count: self.count,
            min_us: if self.count == 0 { 0.0 } else { us(self.min) },
            mean_us: if self.count == 0 {
                0.0
            } else {
                (self.sum as f64 / self.count as f64) / 1_000.0
            },
            p50_us: us(self.quantile(0.50)),
            p90_us: us(self.quantile(0.90)),
            p99_us: us(self.quantile(0.99)),
            p999_us: us(self.quantile(0.999)),
            max_us: us(self.max),
            histogram: bins,
        }
    }
}

/// One bin of the coarse histogram: values below `below_us` and at or above the previous
/// bin's edge (`None`: the open last bin).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bin {
    /// Upper edge (µs), exclusive; `null` for the last bin.
    pub below_us: Option<f64>,
    /// Number of values.
    pub count: u64,
}

/// Percentiles and a coarse histogram of one timing quantity (µs).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HistogramSummary {
    /// Number of values.
    pub count: u64,
    /// Smallest.
    pub min_us: f64,
    /// Mean.
    pub mean_us: f64,
    /// Median.
    pub p50_us: f64,
    /// 90th percentile.
    pub p90_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// 99.9th percentile.
    pub p999_us: f64,
    /// Largest (exact).
    pub max_us: f64,
    /// Counts between the edges of [`REPORT_EDGES_US`] (empty end bins dropped).
    pub histogram: Vec<Bin>,
}

impl HistogramSummary {
    /// `p50 / p99 / p99.9 / max` in µs, one line.
    pub fn line(&self) -> String {
        format!(
            "p50 {:>8.1}  p99 {:>8.1}  p99.9 {:>8.1}  max {:>9.1} µs",
            self.p50_us, self.p99_us, self.p999_us, self.max_us
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_cover_and_are_monotone() {
        let mut prev_hi = 0;
        for i in 0..BUCKETS {
            let (lo, hi) = bounds(i);
            assert_eq!(lo, prev_hi, "bucket {i}");
            assert!(hi > lo);
            assert_eq!(index(lo), i);
            assert_eq!(index(hi - 1), i);
            prev_hi = hi;
            if hi == u64::MAX {
                break;
            }
        }
        assert_eq!(index(u64::MAX), BUCKETS - 1);
    }

    #[test]
    fn quantiles_within_bucket_precision() {
        let mut h = LogHistogram::new();
        for v in 1..=100_000u64 {
            h.record(v * 10);
        }
        for (q, exact) in [(0.5, 500_000.0), (0.99, 990_000.0), (0.999, 999_000.0)] {
            let got = h.quantile(q) as f64;
            assert!((got - exact).abs() / exact < 1.0 / 32.0, "q {q}: {got} vs {exact}");
            assert!(got >= exact);
        }
        assert_eq!(h.quantile(1.0), 1_000_000);
        assert_eq!(h.max(), 1_000_000);
        let s = h.summary();
        assert_eq!(s.count, 100_000);
        assert!((s.mean_us - 500.005).abs() < 1e-6);
        let total: u64 = s.histogram.iter().map(|b| b.count).sum();
        assert_eq!(total, 100_000);
        assert!(s.histogram.last().unwrap().below_us.is_some());
    }

    #[test]
    fn empty_and_reset() {
        let mut h = LogHistogram::new();
        assert_eq!(h.quantile(0.5), 0);
        assert!(h.summary().histogram.is_empty());
        h.record(5);
        assert_eq!(h.quantile(0.5), 5);
        assert_eq!(h.count_at_least(5), 1);
        assert_eq!(h.count_at_least(6), 0);
        h.reset();
        assert_eq!(h.count(), 0);
    }
}
