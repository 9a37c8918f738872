//! Min/max envelopes of signals over time buckets, for plots that do not alias.

/// A min/max envelope of signals over fixed time buckets: what a plot needs to draw a trace
/// without aliasing (every extreme of every control step is kept, whatever the plot's width).
/// Stored flat (`width` values per bucket) so that filling it does not allocate once its
/// capacity is reserved.
#[derive(Clone, Debug, Default)]
pub struct Envelope {
    width: usize,
    t: Vec<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
    open: bool,
}

impl Envelope {
    /// An empty envelope of `width` signals with room for `buckets` buckets.
    pub fn with_capacity(width: usize, buckets: usize) -> Self {
        Self {
            width,
            t: Vec::with_capacity(buckets),
            min: Vec::with_capacity(buckets * width),
            max: Vec::with_capacity(buckets * width),
            open: false,
        }
    }

    /// Adds a sample into the bucket that starts at `bucket_t` (a new bucket when it differs
    /// from the current one's start). Values beyond the width are ignored; a short sample
    /// leaves the rest of a new bucket's row NaN. A sample is a bucket whose minima and maxima
    /// are its values: [`push_bucket`](Self::push_bucket) of `v` and `v`.
    #[inline]
    pub fn push(&mut self, bucket_t: f64, v: &[f64]) {
        self.push_bucket(bucket_t, v, v);
    }

    /// Adds a bucket that starts at `bucket_t` with the minima `lo` and maxima `hi` of its
    /// samples (merged into the current one when it starts at the same time). Values beyond
    /// the width are ignored; short rows leave the rest of a new bucket NaN.
    #[inline]
    pub fn push_bucket(&mut self, bucket_t: f64, lo: &[f64], hi: &[f64]) {
        let w = self.width;
        let (lo, hi) = (&lo[..lo.len().min(w)], &hi[..hi.len().min(w)]);
        if self.open && self.t.last() == Some(&bucket_t) {
            let base = self.min.len() - w;
            for (m, &x) in self.min[base..].iter_mut().zip(lo) {
                *m = m.min(x);
            }
            for (m, &x) in self.max[base..].iter_mut().zip(hi) {
                *m = m.max(x);
            }
        } else {
            self.open = true;
            self.t.push(bucket_t);
            let end = self.min.len() + w;
            self.min.extend_from_slice(lo);
            self.max.extend_from_slice(hi);
            self.min.resize(end, f64::NAN);
            self.max.resize(end, f64::NAN);
        }
    }

    /// Number of buckets.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// True if there is no bucket.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Number of signals.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Start times of the buckets (s).
    pub fn times(&self) -> &[f64] {
        &self.t
    }

    /// `(min, max)` of signal `j` over bucket `b`.
    pub fn get(&self, b: usize, j: usize) -> (f64, f64) {
        (self.min[b * self.width + j], self.max[b * self.width + j])
    }

    /// Signal `j` as `(t, min, max)` columns.
    pub fn signal(&self, j: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let lo = (0..self.len()).map(|b| self.get(b, j).0).collect();
        let hi = (0..self.len()).map(|b| self.get(b, j).1).collect();
        (self.t.clone(), lo, hi)
    }
}

/// The open bucket of an [`Envelope`] of `W` signals, kept in fixed arrays: a sample into it
/// is `W` minima and `W` maxima, with no look-up in the envelope's vectors. The envelope gets
/// the bucket when the next one opens, or at [`close`](Self::close), which must be called
/// before the envelope is read. Bit for bit the envelope that [`Envelope::push`] of the
/// same samples builds (the same minima and maxima, taken in the same order).
#[derive(Clone, Copy, Debug)]
pub struct OpenBucket<const W: usize> {
    t: f64,
    lo: [f64; W],
    hi: [f64; W],
    open: bool,
}

impl<const W: usize> Default for OpenBucket<W> {
    fn default() -> Self {
        Self {
            t: 0.0,
            lo: [f64::NAN; W],
            hi: [f64::NAN; W],
            open: false,
        }
    }
}

impl<const W: usize> OpenBucket<W> {
    /// Adds a sample into the bucket that starts at `bucket_t`; a different start hands the
    /// open bucket to `env` and opens a new one.
    #[inline]
    pub fn push(&mut self, env: &mut Envelope, bucket_t: f64, v: &[f64; W]) {
        if self.open && self.t == bucket_t {
            for i in 0..W {
                self.lo[i] = self.lo[i].min(v[i]);
                self.hi[i] = self.hi[i].max(v[i]);
            }
        } else {
            self.close(env);
            *self = Self {
                t: bucket_t,
                lo: *v,
                hi: *v,
                open: true,
            };
        }
    }

    /// Hands the open bucket, if any, to `env`.
    #[cold]
    pub fn close(&mut self, env: &mut Envelope) {
        if std::mem::take(&mut self.open) {
            env.push_bucket(self.t, &self.lo, &self.hi);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{Envelope, OpenBucket};

    /// Samples with repeated bucket starts, NaNs (first in a bucket and later), signed zeros
    /// and infinities: the open bucket builds the envelope `push` does, to the bit.
    #[test]
    fn an_open_bucket_builds_push_s_envelope_to_the_bit() {
        let specials = [f64::NAN, 0.0, -0.0, f64::INFINITY, f64::NEG_INFINITY, 1e-300, -2.5];
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        let (mut a, mut b) = (Envelope::with_capacity(3, 8), Envelope::with_capacity(3, 8));
        let mut open = OpenBucket::<3>::default();
        let mut t = 0.0;
        for _ in 0..20_000 {
            if next() % 7 == 0 {
                t += 0.01;
            }
            let mut v = [0.0; 3];
            for x in &mut v {
                let r = next();
                *x = if r % 5 == 0 {
                    specials[(r >> 8) as usize % specials.len()]
                } else {
                    ((r >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 10.0
                };
            }
            a.push(t, &v);
            open.push(&mut b, t, &v);
        }
        open.close(&mut b);
        open.close(&mut b); // a second close adds nothing
        assert_eq!(a.times(), b.times());
        assert!(a.len() > 2000);
        for k in 0..a.len() {
            for j in 0..3 {
                let ((l1, h1), (l2, h2)) = (a.get(k, j), b.get(k, j));
                assert_eq!(
                    (l1.to_bits(), h1.to_bits()),
                    (l2.to_bits(), h2.to_bits()),
                    "bucket {k}, signal {j}"
                );
            }
        }
        // a narrower envelope keeps its width; a bucket handed over at the same start merges
        let mut c = Envelope::with_capacity(2, 2);
        let mut open = OpenBucket::<3>::default();
        open.push(&mut c, 0.0, &[1.0, 2.0, 3.0]);
        open.close(&mut c);
        c.push_bucket(0.0, &[-1.0, 5.0], &[0.5, 6.0]);
        assert_eq!(
            (c.len(), c.width(), c.get(0, 0), c.get(0, 1)),
            (1, 2, (-1.0, 1.0), (2.0, 6.0))
        );
    }

    #[test]
    fn buckets_keep_every_extreme_and_short_or_long_samples_are_bounded() {
        let mut e = Envelope::with_capacity(2, 4);
        e.push(0.0, &[1.0, -1.0]);
        e.push(0.0, &[3.0, -4.0]);
        e.push(0.0, &[-2.0, 5.0, 99.0]); // the third value is beyond the width
        e.push(0.5, &[7.0]); // a short sample opens a bucket with a NaN
        e.push(0.5, &[6.0, 2.0]);
        assert_eq!(e.len(), 2);
        assert_eq!(e.times(), &[0.0, 0.5]);
        assert_eq!((e.get(0, 0), e.get(0, 1)), ((-2.0, 3.0), (-4.0, 5.0)));
        assert_eq!(e.get(1, 0), (6.0, 7.0));
        // min/max against NaN keep the number: the second signal's first value was missing
        assert_eq!(e.get(1, 1), (2.0, 2.0));
        let (t, lo, hi) = e.signal(0);
        assert_eq!((t, lo, hi), (vec![0.0, 0.5], vec![-2.0, 6.0], vec![3.0, 7.0]));
    }
}
