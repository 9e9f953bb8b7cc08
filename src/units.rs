//! A channel's physical units: what quantity it measures (displacement, velocity, acceleration),
//! its scale to SI, and how its values are printed with a sensible prefix (um, mm/s, m/s^2, g).
//! Channels carry their unit string from the source (the recording's `units` field, the twin's
//! channel list) to every message, record and figure; the analysis itself runs in the
//! channel's own units. Amplitudes print in the run's convention ([`Amplitude`]: 0-pk or
//! pk-pk); every JSON record stays 0-pk and says so.

use serde::{Deserialize, Serialize};

/// How amplitudes are printed: 0-pk (the default, what every JSON record holds) or pk-pk (the
/// proximity-probe habit, API 670, for displacement): twice the 0-pk of each order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
pub enum Amplitude {
    #[default]
    #[serde(rename = "0-pk")]
    #[value(name = "0-pk")]
    ZeroPeak,
    #[serde(rename = "pk-pk")]
    #[value(name = "pk-pk")]
    PeakPeak,
}

impl Amplitude {
    pub fn name(self) -> &'static str {
        match self {
            Amplitude::ZeroPeak => "0-pk",
            Amplitude::PeakPeak => "pk-pk",
        }
    }
    /// From a 0-pk amplitude to this convention.
    pub fn factor(self) -> f64 {
        match self {
            Amplitude::ZeroPeak => 1.0,
            Amplitude::PeakPeak => 2.0,
        }
    }
}

/// Speeds beyond this are not a shaft's, rpm: a speed reading above it is a fault of the
/// source, never a speed to plan work for.
pub const MAX_SPEED_RPM: f64 = 1e6;

/// What a channel measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    Displacement,
    Velocity,
    Acceleration,
    /// A unit this module does not know: values print as they are, with the unit string.
    Other,
}

/// A channel's unit.
#[derive(Debug, Clone, PartialEq)]
pub struct Unit {
    /// As the source named it.
    pub name: String,
    pub quantity: Quantity,
    /// One of this unit in SI (m, m/s, m/s^2).
    pub si: f64,
    /// How [`Unit::show`] and [`Unit::amplitude_display`] print amplitudes.
    pub amplitude: Amplitude,
}

/// Standard gravity, m/s^2 per g.
pub const G: f64 = 9.80665;

impl Unit {
    /// The unit a source names (case-sensitive SI spellings; `um`, `µm` and `micron` for
    /// micrometres, `m/s^2`, `m/s2` and `m/s²` for acceleration, `g` for standard gravity,
    /// `in`, `mil`, `in/s`, `ips` for the inch family).
    pub fn parse(s: &str) -> Self {
        use Quantity::*;
        let t = s.trim();
        let (quantity, si) = match t {
            "m" => (Displacement, 1.0),
            "mm" => (Displacement, 1e-3),
            "um" | "µm" | "μm" | "micron" => (Displacement, 1e-6),
            "nm" => (Displacement, 1e-9),
            "in" => (Displacement, 0.0254),
            "mil" | "mils" => (Displacement, 25.4e-6),
            "m/s" => (Velocity, 1.0),
            "mm/s" => (Velocity, 1e-3),
            "um/s" | "µm/s" => (Velocity, 1e-6),
            "in/s" | "ips" => (Velocity, 0.0254),
            "m/s^2" | "m/s2" | "m/s²" => (Acceleration, 1.0),
            "mm/s^2" | "mm/s2" | "mm/s²" => (Acceleration, 1e-3),
            "g" => (Acceleration, G),
            "mg" => (Acceleration, 1e-3 * G),
            _ => (Other, 1.0),
        };
        Self {
            name: t.to_string(),
            quantity,
            si,
            amplitude: Amplitude::ZeroPeak,
        }
    }

    /// This unit with amplitudes printed in convention `a`.
    pub fn with_amplitude(mut self, a: Amplitude) -> Self {
        self.amplitude = a;
        self
    }

    /// The unit after integrating this one to `to` and how many times: acceleration to
    /// velocity (m/s, once) or displacement (m, twice), velocity to displacement (m, once);
    /// `None` when there is nothing to integrate.
    pub fn integrated(&self, to: Integrate) -> Option<(Unit, u32)> {
        match (self.quantity, to) {
            (Quantity::Acceleration, Integrate::Velocity) => Some((Unit::parse("m/s"), 1)),
            (Quantity::Acceleration, Integrate::Displacement) => Some((Unit::metre(), 2)),
            (Quantity::Velocity, Integrate::Displacement) => Some((Unit::metre(), 1)),
            _ => None,
        }
    }

    /// Displacement in metres (what a channel without units is taken as).
    pub fn metre() -> Self {
        Self::parse("m")
    }

    /// The unit values print in, and the factor from this unit to it: displacement in um,
    /// velocity in mm/s, acceleration in g when the channel is in g (else m/s^2), anything
    /// else as it is.
    pub fn display(&self) -> (&str, f64) {
        match self.quantity {
            Quantity::Displacement => ("um", self.si / 1e-6),
            Quantity::Velocity => ("mm/s", self.si / 1e-3),
            Quantity::Acceleration if self.name.ends_with('g') => ("g", self.si / G),
            Quantity::Acceleration => ("m/s^2", self.si),
            Quantity::Other => (self.name.as_str(), 1.0),
        }
    }

    /// The label and factor for an amplitude (0-pk, in this unit) in the display unit and the
    /// amplitude convention: "um" or "um pk-pk" (twice the value). Signals themselves (an
    /// orbit, a waveform) take [`Unit::display`].
    pub fn amplitude_display(&self) -> (String, f64) {
        let (label, k) = self.display();
        match self.amplitude {
            Amplitude::ZeroPeak => (label.to_string(), k),
            Amplitude::PeakPeak => (format!("{label} pk-pk").trim().to_string(), 2.0 * k),
        }
    }

    /// An amplitude `v` (0-pk, in this unit) printed in the display unit and convention with
    /// four decimals, e.g. "0.7070 um" or "1.4140 um pk-pk".
    pub fn show(&self, v: f64) -> String {
        let (label, k) = self.amplitude_display();
        if label.is_empty() {
            format!("{:.4}", v * k)
        } else {
            format!("{:.4} {label}", v * k)
        }
    }

    /// `v_si` (in SI: m, m/s, m/s^2) in this unit.
    pub fn from_si(&self, v_si: f64) -> f64 {
        v_si / self.si
    }
}

/// What acceleration (or velocity) channels are integrated to before the analysis
/// (`analysis.integrate`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Integrate {
    None,
    Velocity,
    Displacement,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_parse_scale_and_print_with_a_sensible_prefix() {
        assert_eq!(Unit::parse("m").show(7.07e-7), "0.7070 um");
        assert_eq!(Unit::parse("g").show(0.0123), "0.0123 g");
        assert_eq!(Unit::parse("m/s^2").show(0.5), "0.5000 m/s^2");
        assert_eq!(Unit::parse("m/s").show(2e-3), "2.0000 mm/s");
        let mm = Unit::parse("mm");
        let (l, k) = mm.display();
        assert!(l == "um" && (k - 1000.0).abs() < 1e-9, "{l} {k}");
        assert_eq!(Unit::parse("volt").show(1.5), "1.5000 volt");
        // pk-pk doubles amplitudes and says so; signals print as they are.
        let pp = Unit::parse("m").with_amplitude(Amplitude::PeakPeak);
        assert_eq!(pp.show(7.07e-7), "1.4140 um pk-pk");
        assert_eq!(pp.amplitude_display(), ("um pk-pk".to_string(), 2e6));
        assert_eq!(pp.display(), ("um", 1e6));
        assert_eq!(
            Unit::parse("g")
                .with_amplitude(Amplitude::PeakPeak)
                .show(0.01),
            "0.0200 g pk-pk"
        );
        assert_eq!(Unit::parse("").quantity, Quantity::Other);
        assert!((Unit::parse("g").from_si(G) - 1.0).abs() < 1e-15);
        assert_eq!(Unit::parse(" mil ").si, 25.4e-6);
    }
}
