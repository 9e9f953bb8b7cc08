//! The studies' statistics: a sample's mean and SD, the contrast of two groups' amplitudes
//! and of their 2X vectors (Mahalanobis), and the probability-of-detection table with exact
//! intervals and the false-alarm rate's upper bound.

use rotorwatch::monitor::Vector;
use serde::Serialize;

#[derive(Serialize, Clone, Copy)]
pub(super) struct Stat {
    pub(super) mean_um: f64,
    pub(super) sd_um: f64,
}

impl Stat {
    pub(super) fn of(v: &[f64]) -> Self {
        let (m, s) = stat(v);
        Stat {
            mean_um: m * 1e6,
            sd_um: s * 1e6,
        }
    }
}

fn stat(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (m, var.sqrt())
}

/// Mahalanobis distance between the means of two groups of vectors with their pooled
/// covariance (the contrast of two clusters in the 2X plane).
pub(super) fn vector_contrast(h: &[Vector], c: &[Vector]) -> f64 {
    let moments = |v: &[Vector]| {
        let n = v.len() as f64;
        let m = v.iter().sum::<Vector>() / n;
        let mut s = nalgebra::Matrix2::<f64>::zeros();
        for x in v {
            let d = nalgebra::Vector2::new(x.re - m.re, x.im - m.im);
            s += d * d.transpose() / (n - 1.0).max(1.0);
        }
        (m, s)
    };
    let ((mh, sh), (mc, sc)) = (moments(h), moments(c));
    let d = nalgebra::Vector2::new(mc.re - mh.re, mc.im - mh.im);
    match ((sh + sc) / 2.0).try_inverse() {
        Some(inv) => (d.transpose() * inv * d)[(0, 0)].max(0.0).sqrt(),
        None => f64::INFINITY,
    }
}

pub(super) fn contrast(h: &[f64], c: &[f64]) -> f64 {
    let ((mh, sh), (mc, sc)) = (stat(h), stat(c));
    let pooled = ((sh * sh + sc * sc) / 2.0).sqrt();
    (mc - mh) / pooled.max(1e-300)
}

/// Probability of detection within 10 windows per depth, pooled over the speeds (and whatever
/// `speeds` pooled), with exact 95 % intervals; and the false-alarm rate's 95 % upper bound.
/// A run alarmed before the onset counts as not detected.
pub(super) fn pod_table(speeds: &[serde_json::Value], depths: &[f64]) -> serde_json::Value {
    use rotorwatch::dsp::stats::{clopper_pearson, poisson_upper};
    let u = |v: &serde_json::Value| v.as_u64().unwrap_or(0);
    let rows: Vec<_> = depths
        .iter()
        .enumerate()
        .map(|(i, &d)| {
            let (k, n) = speeds.iter().fold((0, 0), |(k, n), s| (k + u(&s["depths"][i]["within_10"]), n + u(&s["depths"][i]["runs"])));
            let (lo, hi) = clopper_pearson(k, n, 0.95);
            serde_json::json!({"depth": d, "within_10": k, "runs": n, "pod": if n > 0 { k as f64 / n as f64 } else { f64::NAN }, "ci95": [lo, hi]})
        })
        .collect();
    let alarms: u64 = speeds.iter().map(|s| u(&s["false_alarms"])).sum();
    let hours: f64 = speeds
        .iter()
        .map(|s| s["healthy_hours"].as_f64().unwrap_or(0.0))
        .sum();
    serde_json::json!({"depths": rows, "false_alarms": alarms, "healthy_hours": hours,
        "false_alarms_per_hour_upper95": if hours > 0.0 { poisson_upper(alarms, 0.95) / hours } else { f64::INFINITY }})
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn the_spread_is_the_sample_sd() {
        // 1, 2, 3, 4: mean 2.5, squared deviations summing to 5, over n - 1 = 3.
        let (m, s) = stat(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(m, 2.5);
        assert!(close(s, (5.0f64 / 3.0).sqrt(), 1e-15), "{s}");
        // One value has no spread (n - 1 is taken as at least 1).
        assert_eq!(stat(&[7.0]), (7.0, 0.0));
        // In micrometres: 1 and 3 um, mean 2 um, SD sqrt 2 um.
        let st = Stat::of(&[1e-6, 3e-6]);
        assert!(close(st.mean_um, 2.0, 1e-12), "{}", st.mean_um);
        assert!(close(st.sd_um, 2f64.sqrt(), 1e-12), "{}", st.sd_um);
    }

    #[test]
    fn the_contrast_is_the_shift_of_the_means_in_pooled_sds() {
        // SD 1 each, means 2 and 5.
        let c = contrast(&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0]);
        assert!(close(c, 3.0, 1e-12), "{c}");
        // SDs 1 and 7 pool to sqrt((1 + 49) / 2) = 5; the means 2 and 12.
        let c = contrast(&[1.0, 2.0, 3.0], &[5.0, 12.0, 19.0]);
        assert!(close(c, 2.0, 1e-12), "{c}");
        // A fall is negative.
        let c = contrast(&[4.0, 5.0, 6.0], &[1.0, 2.0, 3.0]);
        assert!(close(c, -3.0, 1e-12), "{c}");
    }

    #[test]
    fn the_vector_contrast_weighs_a_shift_by_the_scatter_in_its_direction() {
        let group = |sx: f64, sy: f64, at: Vector| -> Vec<Vector> {
            [(sx, 0.0), (-sx, 0.0), (0.0, sy), (0.0, -sy)]
                .iter()
                .map(|&(x, y)| at + Vector::new(x, y))
                .collect()
        };
        let o = Vector::new(0.0, 0.0);
        // Round scatter, covariance 2/3 I: a shift of 5 is 5 / sqrt(2/3) = sqrt 37.5.
        let h = group(1.0, 1.0, o);
        let d = vector_contrast(&h, &group(1.0, 1.0, Vector::new(3.0, 4.0)));
        assert!(close(d, 37.5f64.sqrt(), 1e-12), "{d}");
        // Scatter 8/3 along x and 2/3 along y: a shift of 4 along x gives sqrt 6, across
        // (along y) sqrt 24, twice as far.
        let h = group(2.0, 1.0, o);
        let along = vector_contrast(&h, &group(2.0, 1.0, Vector::new(4.0, 0.0)));
        let across = vector_contrast(&h, &group(2.0, 1.0, Vector::new(0.0, 4.0)));
        assert!(close(along, 6f64.sqrt(), 1e-12), "{along}");
        assert!(close(across, 24f64.sqrt(), 1e-12), "{across}");
        // No scatter at all: any shift is infinitely far.
        let point = |v: Vector| vec![v, v];
        let d = vector_contrast(&point(o), &point(Vector::new(1.0, 1.0)));
        assert_eq!(d, f64::INFINITY);
    }

    #[test]
    fn the_pod_table_pools_the_speeds_with_exact_intervals() {
        let speed = |within: [u64; 3], runs: [u64; 3], alarms: u64, hours: f64| {
            let depths: Vec<_> = (0..3)
                .map(|i| serde_json::json!({"within_10": within[i], "runs": runs[i]}))
                .collect();
            serde_json::json!({"depths": depths, "false_alarms": alarms, "healthy_hours": hours})
        };
        let depths = [0.4, 0.2, 0.1];
        let speeds = [
            speed([5, 3, 0], [5, 5, 0], 0, 1.5),
            speed([5, 2, 0], [5, 5, 0], 0, 0.5),
        ];
        let t = pod_table(&speeds, &depths);
        let f = |v: &serde_json::Value| v.as_f64().expect("a number");
        let row = |i: usize| &t["depths"][i];
        // 10 of 10: (0.025^(1/10), 1).
        assert_eq!(
            (row(0)["within_10"].as_u64(), row(0)["runs"].as_u64()),
            (Some(10), Some(10))
        );
        assert_eq!(f(&row(0)["pod"]), 1.0);
        assert!(
            close(f(&row(0)["ci95"][0]), 0.025f64.powf(0.1), 1e-9),
            "{}",
            row(0)
        );
        assert_eq!(f(&row(0)["ci95"][1]), 1.0);
        // 3 + 2 of 10: 0.5 in (0.18709, 0.81291).
        assert_eq!(f(&row(1)["pod"]), 0.5);
        assert!(close(f(&row(1)["ci95"][0]), 0.187086, 1e-6), "{}", row(1));
        assert!(close(f(&row(1)["ci95"][1]), 0.812914, 1e-6), "{}", row(1));
        // A depth without runs: no proportion (NaN, null in JSON), the whole interval.
        assert!(row(2)["pod"].is_null(), "{}", row(2));
        assert_eq!(row(2)["ci95"], serde_json::json!([0.0, 1.0]));
        // No false alarm in 2 h: at most -ln 0.05 / 2 h (the rule of three).
        assert_eq!(f(&t["healthy_hours"]), 2.0);
        let upper = f(&t["false_alarms_per_hour_upper95"]);
        assert!(close(upper, -(0.05f64.ln()) / 2.0, 1e-9), "{upper}");
        // No healthy running: no bound (infinite, null in JSON).
        let t = pod_table(&[speed([1, 0, 0], [1, 0, 0], 0, 0.0)], &depths);
        assert!(t["false_alarms_per_hour_upper95"].is_null(), "{t}");
    }
}
