//! Whirl-orbit geometry: the turning number of a closed orbit tells an inner loop from a plain
//! ellipse.
//!
//! Over one revolution the direction of the orbit's velocity turns once for a simple orbit and
//! twice when the orbit has an inner loop (a forward 2X larger than half the 1X makes the velocity
//! wind around zero twice). A dent without a loop (2X between a quarter and a half of 1X) changes
//! the curvature's sign but still turns once.

/// Total turning of the velocity direction along the polyline, in whole turns (rounded).
pub fn turning_number(x: &[f64], y: &[f64]) -> i64 {
    let n = x.len().min(y.len());
    if n < 3 {
        return 0;
    }
    let mut total = 0.0;
    let mut prev: Option<f64> = None;
    for i in 1..n {
        let (dx, dy) = (x[i] - x[i - 1], y[i] - y[i - 1]);
        if dx == 0.0 && dy == 0.0 {
            continue;
        }
        let ang = dy.atan2(dx);
        if let Some(p) = prev {
            let mut d = ang - p;
            while d > std::f64::consts::PI {
                d -= 2.0 * std::f64::consts::PI;
            }
            while d < -std::f64::consts::PI {
                d += 2.0 * std::f64::consts::PI;
            }
            total += d;
        }
        prev = Some(ang);
    }
    (total / (2.0 * std::f64::consts::PI)).round() as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn orbit(r2: f64) -> (Vec<f64>, Vec<f64>) {
        let n = 400;
        (0..=n)
            .map(|i| {
                let t = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                (
                    t.cos() + r2 * (2.0 * t).cos(),
                    t.sin() + r2 * (2.0 * t).sin(),
                )
            })
            .unzip()
    }

    #[test]
    fn turning_number_counts_inner_loops() {
        for (r2, want) in [(0.0, 1), (0.1, 1), (0.4, 1), (0.6, 2), (1.5, 2)] {
            let (x, y) = orbit(r2);
            assert_eq!(turning_number(&x, &y), want, "2X/1X = {r2}");
        }
        let (x, y) = orbit(0.6);
        let xr: Vec<f64> = x.iter().rev().cloned().collect();
        let yr: Vec<f64> = y.iter().rev().cloned().collect();
        assert_eq!(turning_number(&xr, &yr), -2);
    }
}
