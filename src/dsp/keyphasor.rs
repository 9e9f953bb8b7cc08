//! The phase reference of order readings: the shaft angle at a window's centre from the
//! keyphasor's once-per-revolution marks, and 1X, 2X, ... as vectors against it (against k
//! times the 1X's phase when there are no marks), so that a vector's phase follows the rotor
//! and not the window's timing.

use rustfft::num_complex::Complex;

use super::orders::{wrap_deg, OrderReading};

/// The shaft angle at `centre_ns` since the last keyphasor mark at or before it (else the
/// first mark), degrees; None without marks or speed.
pub fn shaft_angle_deg(marks: &[u64], centre_ns: u64, speed_hz: f64) -> Option<f64> {
    let last = marks
        .iter()
        .filter(|&&m| m <= centre_ns)
        .max()
        .copied()
        .or_else(|| marks.iter().min().copied())?;
    // Difference first: Unix-epoch ns exceed f64's exact integers.
    (speed_hz > 0.0).then(|| 360.0 * speed_hz * (centre_ns as i128 - last as i128) as f64 * 1e-9)
}

/// Order `o`'s vector against the keyphasor at shaft angle `theta` (deg), or against k times
/// the 1X's phase `p1` without one.
fn referenced_order(o: &OrderReading, theta: Option<f64>, p1: f64) -> Complex<f64> {
    let k = o.order as f64;
    let p = match theta {
        Some(t) => o.phase_deg - k * t,
        None => o.phase_deg - k * p1,
    };
    Complex::from_polar(o.amplitude, wrap_deg(p).to_radians())
}

/// Shaft angle reference: the vectors of `orders` (CWT or FFT readings of 1X, 2X, ...; phases
/// at the window centre) against the keyphasor, or, without one, order k against k times the
/// 1X's phase (the 1X itself then at 0 deg). `marks` are keyphasor times on the clock of
/// `centre_ns`, the window's centre.
pub fn referenced_orders(
    orders: &[OrderReading],
    marks: &[u64],
    centre_ns: u64,
    speed_hz: f64,
) -> Vec<Complex<f64>> {
    let theta = shaft_angle_deg(marks, centre_ns, speed_hz);
    let p1 = orders.first().map_or(0.0, |o| o.phase_deg);
    orders
        .iter()
        .map(|o| referenced_order(o, theta, p1))
        .collect()
}

/// The 1X, 2X and 3X of [`referenced_orders`] (zero where `orders` lacks one), without
/// allocating (the daemon's per-window path).
pub fn referenced(
    orders: &[OrderReading],
    marks: &[u64],
    centre_ns: u64,
    speed_hz: f64,
) -> [Complex<f64>; 3] {
    let theta = shaft_angle_deg(marks, centre_ns, speed_hz);
    let p1 = orders.first().map_or(0.0, |o| o.phase_deg);
    std::array::from_fn(|k| {
        orders
            .get(k)
            .map_or(Complex::new(0.0, 0.0), |o| referenced_order(o, theta, p1))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn order(k: u32, amplitude: f64, phase_deg: f64) -> OrderReading {
        OrderReading {
            order: k,
            freq_hz: k as f64,
            amplitude,
            phase_deg,
            coherence: 1.0,
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn the_shaft_angle_counts_from_the_last_mark_at_or_before_the_centre() {
        let marks = [1_000_000_000, 2_000_000_000, 3_000_000_000];
        // A quarter of a second after the mark at 2 s, at one turn a second.
        let a = shaft_angle_deg(&marks, 2_250_000_000, 1.0).unwrap();
        assert!(close(a, 90.0), "{a}");
        assert_eq!(shaft_angle_deg(&marks, 2_000_000_000, 1.0), Some(0.0));
        // Before every mark: back from the first.
        let a = shaft_angle_deg(&marks, 500_000_000, 2.0).unwrap();
        assert!(close(a, -360.0), "{a}");
        assert_eq!(shaft_angle_deg(&[], 2_250_000_000, 1.0), None);
        assert_eq!(shaft_angle_deg(&marks, 2_250_000_000, 0.0), None);
    }

    #[test]
    fn the_shaft_angle_is_exact_on_unix_epoch_clocks() {
        // A mark 1.7e18 ns after the epoch, where f64 steps by 256 ns: 5 ms at 50 Hz is a
        // quarter turn only if the difference is taken before the conversion.
        let mark = 1_700_000_000_000_000_000u64;
        let a = shaft_angle_deg(&[mark], mark + 5_000_000, 50.0).unwrap();
        assert!(close(a, 90.0), "{a}");
    }

    #[test]
    fn orders_are_referenced_to_the_keyphasor_or_else_to_the_1x() {
        let orders = [order(1, 2.0, 30.0), order(2, 0.5, 100.0)];
        let deg = |v: Complex<f64>| v.arg().to_degrees();
        // The shaft a quarter turn past its mark: order k turns back by k x 90 deg.
        let (marks, centre) = ([0, 1_000_000_000], 1_250_000_000);
        let v = referenced_orders(&orders, &marks, centre, 1.0);
        assert_eq!(v.len(), 2);
        assert!(close(v[0].norm(), 2.0) && close(deg(v[0]), -60.0), "{v:?}");
        assert!(close(v[1].norm(), 0.5) && close(deg(v[1]), -80.0), "{v:?}");
        // Without marks order k against k times the 1X's phase: the 1X at 0 deg.
        let w = referenced_orders(&orders, &[], centre, 1.0);
        assert!(close(deg(w[0]), 0.0) && close(deg(w[1]), 40.0), "{w:?}");
        // The fixed-size form: the same, and zero for the 3X that is not there.
        let r = referenced(&orders, &marks, centre, 1.0);
        assert_eq!(&r[..2], &v[..]);
        assert_eq!(r[2], Complex::new(0.0, 0.0));
    }
}
