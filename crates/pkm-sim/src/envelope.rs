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
    /// from the current one's start).
    #[inline]
    pub fn push(&mut self, bucket_t: f64, v: impl Iterator<Item = f64>) {
        let w = self.width;
        if self.open && self.t.last() == Some(&bucket_t) {
            let base = self.min.len() - w;
            for (i, x) in v.take(w).enumerate() {
                let (lo, hi) = (&mut self.min[base + i], &mut self.max[base + i]);
                *lo = lo.min(x);
                *hi = hi.max(x);
            }
        } else {
            self.open = true;
            self.t.push(bucket_t);
            let before = self.min.len();
            for x in v.take(w) {
                self.min.push(x);
                self.max.push(x);
            }
            // a short iterator still fills the bucket's row
            while self.min.len() < before + w {
                self.min.push(f64::NAN);
                self.max.push(f64::NAN);
            }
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
