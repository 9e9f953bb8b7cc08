//! Simulator physics, convergence and the orbit's inner loop.

use super::scenario::Scenario;
use super::sim::Simulator;
use crate::dsp::orders::fft_orders;

/// 1X and 2X amplitude (m) of disk-2 x and y over `seconds` of output.
pub fn orders_of(sc: &Scenario, seconds: f64) -> [[f64; 2]; 2] {
    let mut sim = Simulator::new(sc).unwrap();
    let n = (seconds * sc.rate_hz) as usize;
    let (mut x, mut y) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for _ in 0..n {
        let (v, _) = sim.next_sample();
        x.push(v[0]);
        y.push(v[1]);
    }
    let f = sc.rpm_at(0.0) / 60.0;
    let ox = fft_orders(&x, sc.rate_hz, f, 2);
    let oy = fft_orders(&y, sc.rate_hz, f, 2);
    [[ox[0].amplitude, ox[1].amplitude], [oy[0].amplitude, oy[1].amplitude]]
}

pub fn quiet(rpm: f64, depth: f64) -> Scenario {
    let mut sc = Scenario::default();
    sc.speed.rpm = rpm;
    sc.crack.depth_ratio = depth;
    sc.interference.enabled = false;
    sc
}

#[test]
fn print_orders() {
    for d in [0.0, 0.2, 0.4] {
        for rpm in [1000.0, 2000.0, 3000.0] {
            let t = std::time::Instant::now();
            let o = orders_of(&quiet(rpm, d), 2.0);
            println!("depth {d} rpm {rpm}: 1X {:.3e} {:.3e} 2X {:.3e} {:.3e} ({:?})", o[0][0], o[1][0], o[0][1], o[1][1], t.elapsed());
        }
    }
}
