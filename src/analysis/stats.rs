//! Statistics over seeds: mean and sample standard deviation, and Welch's unequal-variance
//! t-test (two-sided), as the paper compares every agent against GN (alpha 0.05).

use statrs::distribution::{ContinuousCDF, StudentsT};

/// Mean and sample standard deviation (n - 1); std is 0 for fewer than two values.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    if xs.len() < 2 {
        return (mean, 0.0);
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

/// The result of a Welch test of `a` against `b`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Welch {
    /// (mean a - mean b) / sqrt(var a / n a + var b / n b).
    pub t: f64,
    /// Welch-Satterthwaite degrees of freedom.
    pub dof: f64,
    /// Two-sided p-value.
    pub p: f64,
}

impl Welch {
    /// Significant at `alpha` (the paper's stars use 0.05).
    pub fn significant(&self, alpha: f64) -> bool {
        self.p < alpha
    }
}

/// Welch's t-test; `None` when either side has fewer than two values or both have no
/// variance (the test is undefined).
pub fn welch_t_test(a: &[f64], b: &[f64]) -> Option<Welch> {
    if a.len() < 2 || b.len() < 2 {
        return None;
    }
    let (ma, sa) = mean_std(a);
    let (mb, sb) = mean_std(b);
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (va, vb) = (sa * sa / na, sb * sb / nb);
    if va + vb == 0.0 {
        return None;
    }
    let t = (ma - mb) / (va + vb).sqrt();
    let dof = (va + vb).powi(2) / (va * va / (na - 1.0) + vb * vb / (nb - 1.0));
    let dist = StudentsT::new(0.0, 1.0, dof).ok()?;
    let p = 2.0 * (1.0 - dist.cdf(t.abs()));
    Some(Welch { t, dof, p })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn welch_matches_independent_values() {
        // Expected t, dof and p computed independently (SciPy 1.17.1,
        // scipy.stats.ttest_ind(a, b, equal_var=False)); see the constants below.
        let a = [
            27.5, 21.0, 19.0, 23.6, 17.0, 17.9, 16.9, 20.1, 21.9, 22.6, 23.1, 19.6, 19.0, 21.7,
            21.4,
        ];
        let b = [
            27.1, 22.0, 20.8, 23.4, 23.4, 23.5, 25.8, 22.0, 24.8, 20.2, 21.9, 22.1, 22.9, 20.5,
            24.4,
        ];
        let w = welch_t_test(&a, &b).unwrap();
        assert!((w.t - EXPECTED_T).abs() < 1e-9, "t {}", w.t);
        assert!((w.dof - EXPECTED_DOF).abs() < 1e-9, "dof {}", w.dof);
        assert!((w.p - EXPECTED_P).abs() < 1e-9, "p {}", w.p);
        assert!(w.significant(0.05));
        // Success rates over 5 seeds, as the paper compares them.
        let gn = [0.74, 0.77, 0.73, 0.76, 0.75];
        let ds = [0.22, 0.31, 0.18, 0.27, 0.25];
        let w = welch_t_test(&ds, &gn).unwrap();
        assert!(
            (w.t - EXPECTED_T2).abs() < 1e-9
                && (w.dof - EXPECTED_DOF2).abs() < 1e-9
                && (w.p - EXPECTED_P2).abs() < 1e-12,
            "{w:?}"
        );
    }

    #[test]
    fn undefined_cases() {
        assert!(welch_t_test(&[1.0], &[1.0, 2.0]).is_none());
        assert!(welch_t_test(&[1.0, 1.0], &[2.0, 2.0]).is_none());
        assert_eq!(mean_std(&[2.0]), (2.0, 0.0));
    }
}

/// Values from SciPy 1.17.1, `scipy.stats.ttest_ind(a, b, equal_var=False)`.
#[cfg(test)]
const EXPECTED_T: f64 = -2.455356398286006;
#[cfg(test)]
const EXPECTED_DOF: f64 = 24.988529290231416;
#[cfg(test)]
const EXPECTED_P: f64 = 0.021378001462866992;
#[cfg(test)]
const EXPECTED_T2: f64 = -21.76948432465027;
#[cfg(test)]
const EXPECTED_DOF2: f64 = 4.814425042732179;
#[cfg(test)]
const EXPECTED_P2: f64 = 5.3865770219319495e-06;
