//! The run loop's cadences (plot buckets, record steps, series rows), counted rather than
//! divided.

/// Which records step `k` is due for, counted rather than divided: the loop observes its
/// steps in order, one at a time, so each cadence's next step is known; a step out of that
/// order (none in a run) is answered by division, the same answer.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Cadence {
    /// The periods (in steps, each ≥ 1) of the plot buckets, the records and the series rows.
    every: [usize; 3],
    /// The step expected next.
    next_k: usize,
    /// The next step that opens a plot bucket, is recorded, is logged to the series (so the
    /// current bucket starts at `next[0] − every[0]`).
    next: [usize; 3],
}

/// What [`Cadence::at`] says of a step.
pub(crate) struct Due {
    pub(crate) bucket_start: usize,
    pub(crate) record: bool,
    pub(crate) log: bool,
}

impl Cadence {
    /// The cadences of periods `[bucket, record, log]` (each ≥ 1), from step 0.
    pub(crate) fn new(every: [usize; 3]) -> Self {
        Self {
            every,
            next_k: 0,
            next: [0; 3],
        }
    }

    /// Step `k`: the start of its bucket (`k` rounded down to a multiple of the bucket
    /// period) and whether `k` is a multiple of the record and log periods.
    #[inline]
    pub(crate) fn at(&mut self, k: usize) -> Due {
        let every = self.every;
        if k != self.next_k {
            // resynchronize: the multiples of each period at or after k
            self.next = every.map(|e| k.div_ceil(e) * e);
        }
        self.next_k = k + 1;
        let hit = [0, 1, 2].map(|i| k == self.next[i]);
        for i in 0..3 {
            if hit[i] {
                self.next[i] += every[i];
            }
        }
        Due {
            bucket_start: self.next[0] - every[0],
            record: hit[1],
            log: hit[2],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Cadence;

    #[test]
    fn counted_cadence_is_the_division_in_order_and_out_of_it() {
        for every in [[1, 1, 1], [100, 10, 200], [7, 3, 9], [100, 10, 10]] {
            let mut c = Cadence::new(every);
            let ks: Vec<usize> = (0..2000)
                .chain([5000, 5001, 4999, 0, 1, 7777])
                .chain(7778..8100)
                .collect();
            for k in ks {
                let d = c.at(k);
                assert_eq!(d.bucket_start, k - k % every[0], "k {k} {every:?}");
                assert_eq!(d.record, k.is_multiple_of(every[1]), "k {k} {every:?}");
                assert_eq!(d.log, k.is_multiple_of(every[2]), "k {k} {every:?}");
            }
        }
    }
}
