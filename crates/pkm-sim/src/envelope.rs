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
    /// leaves the rest of a new bucket's row NaN.
    #[inline]
    pub fn push(&mut self, bucket_t: f64, v: &[f64]) {
        let w = self.width;
        let v = &v[..v.len().min(w)];
        if self.open && self.t.last() == Some(&bucket_t) {
            let base = self.min.len() - w;
            let (lo, hi) = (&mut self.min[base..], &mut self.max[base..]);
            for ((lo, hi), &x) in lo.iter_mut().zip(hi.iter_mut()).zip(v) {
                *lo = lo.min(x);
                *hi = hi.max(x);
            }
        } else {
            self.open = true;
            self.t.push(bucket_t);
            let end = self.min.len() + w;
            self.min.extend_from_slice(v);
            self.max.extend_from_slice(v);
            self.min.resize(end, f64::NAN);
            self.max.resize(end, f64::NAN);
        }
    }

    /// [`push`](Self::push) of a fixed-size sample: the same result, with the running min/max
    /// on arrays the compiler can unroll and vectorize when `W` is the envelope's width.
    #[inline]
    pub fn push_array<const W: usize>(&mut self, bucket_t: f64, v: &[f64; W]) {
        if W == self.width && self.open && self.t.last() == Some(&bucket_t) {
            let base = self.min.len() - W;
            let lo: Result<&mut [f64; W], _> = (&mut self.min[base..]).try_into();
            let hi: Result<&mut [f64; W], _> = (&mut self.max[base..]).try_into();
            if let (Ok(lo), Ok(hi)) = (lo, hi) {
                for i in 0..W {
                    lo[i] = lo[i].min(v[i]);
                    hi[i] = hi[i].max(v[i]);
                }
                return;
            }
        }
        self.push(bucket_t, v);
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

#[cfg(test)]
mod tests {
    use super::Envelope;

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
        // the fixed-size form gives the same envelope
        let mut f = Envelope::with_capacity(2, 4);
        f.push_array(0.0, &[1.0, -1.0]);
        f.push_array(0.0, &[3.0, -4.0]);
        f.push(0.0, &[-2.0, 5.0, 99.0]);
        f.push_array(0.5, &[7.0]);
        f.push_array(0.5, &[6.0, 2.0]);
        for b in 0..2 {
            for j in 0..2 {
                assert_eq!(f.get(b, j), e.get(b, j));
            }
        }
        let (t, lo, hi) = e.signal(0);
        assert_eq!((t, lo, hi), (vec![0.0, 0.5], vec![-2.0, 6.0], vec![3.0, 7.0]));
    }
}
