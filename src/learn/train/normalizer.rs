//! Running mean / std of network inputs (docs/learning.md#normalisers): raw values are
//! clipped to +-5, normalised with the running statistics (std floored at 0.01), and the result
//! clipped to +-5 again. Sums are kept in f64 and merge exactly across workers.

/// Clip applied to raw inputs and to normalised values.
pub const CLIP: f32 = 5.0;
/// Smallest standard deviation used.
pub const STD_FLOOR: f64 = 0.01;

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Normalizer {
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
    count: u64,
    /// Statistics used by `normalize`, refreshed by `recompute` (as the original updates them
    /// once per cycle, not per sample).
    mean: Vec<f32>,
    std: Vec<f32>,
}

impl Normalizer {
    pub fn new(len: usize) -> Normalizer {
        Normalizer {
            sum: vec![0.0; len],
            sum_sq: vec![0.0; len],
            count: 0,
            mean: vec![0.0; len],
            std: vec![1.0; len],
        }
    }

    pub fn len(&self) -> usize {
        self.sum.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sum.is_empty()
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// Adds rows of `len()` values each (raw values, clipped first).
    pub fn update(&mut self, rows: &[f32]) {
        let n = self.len();
        assert_eq!(rows.len() % n.max(1), 0, "rows of {n} values");
        for row in rows.chunks_exact(n) {
            for (i, &v) in row.iter().enumerate() {
                let v = f64::from(v.clamp(-CLIP, CLIP));
                self.sum[i] += v;
                self.sum_sq[i] += v * v;
            }
            self.count += 1;
        }
    }

    /// Adds another worker's sums (the MPI allreduce of the original, in a fixed order).
    pub fn merge(&mut self, other: &Normalizer) {
        assert_eq!(self.len(), other.len());
        for i in 0..self.len() {
            self.sum[i] += other.sum[i];
            self.sum_sq[i] += other.sum_sq[i];
        }
        self.count += other.count;
    }

    /// The raw sums and the count as f64, in one vector `[sum.., sum_sq.., count]`: what
    /// workers all-reduce.
    pub fn sums(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(2 * self.len() + 1);
        v.extend_from_slice(&self.sum);
        v.extend_from_slice(&self.sum_sq);
        v.push(self.count as f64);
        v
    }

    /// Statistics of `len` values whose sums are `sums`, in the layout of [`Normalizer::sums`]
    /// (another process's running sums, to go on adding to).
    pub fn from_sums(len: usize, sums: &[f64]) -> Normalizer {
        let mut n = Normalizer::new(len);
        n.sum.copy_from_slice(&sums[..len]);
        n.sum_sq.copy_from_slice(&sums[len..2 * len]);
        n.count = sums[2 * len] as u64;
        n
    }

    /// Adds sums in the layout of [`Normalizer::sums`].
    pub fn add_sums(&mut self, sums: &[f64]) {
        let n = self.len();
        assert_eq!(sums.len(), 2 * n + 1, "normaliser sums");
        for i in 0..n {
            self.sum[i] += sums[i];
            self.sum_sq[i] += sums[n + i];
        }
        self.count += sums[2 * n] as u64;
    }

    /// Refreshes the mean and std from the sums.
    pub fn recompute(&mut self) {
        if self.count == 0 {
            return;
        }
        let c = self.count as f64;
        for i in 0..self.len() {
            let mean = self.sum[i] / c;
            let var = (self.sum_sq[i] / c - mean * mean).max(STD_FLOOR * STD_FLOOR);
            self.mean[i] = mean as f32;
            self.std[i] = var.sqrt() as f32;
        }
    }

    /// Normalises `x` in place.
    pub fn normalize(&self, x: &mut [f32]) {
        assert_eq!(x.len(), self.len());
        for (i, v) in x.iter_mut().enumerate() {
            let raw = v.clamp(-CLIP, CLIP);
            *v = ((raw - self.mean[i]) / self.std[i]).clamp(-CLIP, CLIP);
        }
    }

    pub fn mean(&self) -> &[f32] {
        &self.mean
    }

    pub fn std(&self) -> &[f32] {
        &self.std
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_std_floor_and_clips() {
        let mut n = Normalizer::new(2);
        n.update(&[1.0, 3.0, 3.0, 3.0, 100.0, 3.0]);
        n.recompute();
        // Column 0: raw 1, 3, and 100 clipped to 5 -> mean 3, std sqrt(8/3).
        assert!((n.mean()[0] - 3.0).abs() < 1e-6);
        assert!((n.std()[0] - (8.0f32 / 3.0).sqrt()).abs() < 1e-5);
        // Column 1 is constant: the floor.
        assert_eq!(n.std()[1], 0.01);
        let mut x = [3.0, 4.0];
        n.normalize(&mut x);
        assert_eq!(x, [0.0, 5.0]);
    }

    #[test]
    fn merging_workers_equals_one_normalizer() {
        let rows: Vec<f32> = (0..40).map(|i| (i as f32 * 0.37).sin()).collect();
        let mut all = Normalizer::new(4);
        all.update(&rows);
        let (mut a, mut b) = (Normalizer::new(4), Normalizer::new(4));
        a.update(&rows[..20]);
        b.update(&rows[20..]);
        a.merge(&b);
        all.recompute();
        a.recompute();
        assert_eq!(all.mean(), a.mean());
        assert_eq!(all.std(), a.std());
    }
}
