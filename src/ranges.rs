//! Documented ranges of numeric settings: one table per file kind (daemon configuration,
//! scenario), checked by the same code that validates the file, printed into
//! docs/ranges.md (a test keeps that page equal to the tables), and driven to both ends by
//! the tests.
//!
//! A key is found in the file's serde form (dotted path, `[i]` for a list element), so a
//! table names exactly what a user writes in TOML.

use serde::Serialize;

/// The closed range `min..=max` of one numeric key.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyRange {
    /// Dotted path as written in TOML, e.g. `window.length_s`; `[*]` covers every element.
    pub key: &'static str,
    pub min: f64,
    pub max: f64,
    /// Whole numbers only.
    pub integer: bool,
    /// Unit for the docs ("" when the value has none).
    pub unit: &'static str,
}

/// A range of real values.
pub const fn real(key: &'static str, min: f64, max: f64, unit: &'static str) -> KeyRange {
    KeyRange {
        key,
        min,
        max,
        integer: false,
        unit,
    }
}

/// A range of whole numbers.
pub const fn int(key: &'static str, min: u64, max: u64) -> KeyRange {
    KeyRange {
        key,
        min: min as f64,
        max: max as f64,
        integer: true,
        unit: "",
    }
}

impl KeyRange {
    /// The range as the docs and error messages write it.
    pub fn text(&self) -> String {
        let unit = if self.unit.is_empty() {
            String::new()
        } else {
            format!(" {}", self.unit)
        };
        format!(
            "{}..={}{unit}",
            fmt(self.min, self.integer),
            fmt(self.max, self.integer)
        )
    }
}

fn fmt(v: f64, integer: bool) -> String {
    if integer {
        format!("{}", v as u64)
    } else {
        format!("{v}")
    }
}

/// The values at `key` in `root` (one, or one per element for `[*]`), with their full names.
fn values(root: &toml::Value, key: &str) -> Vec<(String, f64)> {
    let mut out = vec![(String::new(), root.clone())];
    for part in key.split('.') {
        let (name, each) = match part.strip_suffix("[*]") {
            Some(n) => (n, true),
            None => (part, false),
        };
        out = out
            .into_iter()
            .filter_map(|(path, v)| {
                v.get(name).cloned().map(|v| {
                    (
                        if path.is_empty() {
                            name.to_string()
                        } else {
                            format!("{path}.{name}")
                        },
                        v,
                    )
                })
            })
            .flat_map(|(path, v)| match (&v, each) {
                (toml::Value::Array(a), true) => a
                    .iter()
                    .enumerate()
                    .map(|(i, e)| (format!("{path}[{i}]"), e.clone()))
                    .collect::<Vec<_>>(),
                _ => vec![(path, v)],
            })
            .collect();
    }
    out.into_iter()
        .filter_map(|(p, v)| match v {
            toml::Value::Integer(i) => Some((p, i as f64)),
            toml::Value::Float(f) => Some((p, f)),
            _ => None,
        })
        .collect()
}

/// The first value of `settings` outside its range: (key, value, the range it must be in).
pub fn check(settings: &impl Serialize, table: &[KeyRange]) -> Result<(), KeyError> {
    let root = toml::Value::try_from(settings)
        .map_err(|e| KeyError::new("(settings)".into(), String::new(), e.to_string()))?;
    for r in table {
        for (key, v) in values(&root, r.key) {
            if !(v.is_finite() && v >= r.min && v <= r.max) {
                let value = if r.integer && v.fract() == 0.0 && v.abs() < 1e15 {
                    format!("{}", v as i64)
                } else if v != 0.0 && (v.abs() >= 1e9 || v.abs() < 1e-4) {
                    format!("{v:e}")
                } else {
                    format!("{v}")
                };
                return Err(KeyError::new(
                    key,
                    value,
                    format!("must be in {}", r.text()),
                ));
            }
        }
    }
    Ok(())
}

/// A value its key does not allow: the key (dotted, as in the file), the value as written and
/// why. What every section's validation returns; the configuration's error adds the file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{key} = {value}: {reason}")]
pub struct KeyError {
    pub key: String,
    pub value: String,
    pub reason: String,
}

impl KeyError {
    pub fn new(key: String, value: String, reason: String) -> Self {
        Self { key, value, reason }
    }

    /// The same problem with its key under `prefix` (a section's check names keys in it).
    pub fn under(self, prefix: &str) -> Self {
        Self {
            key: format!("{prefix}.{}", self.key),
            ..self
        }
    }
}

/// A table as Markdown rows: key, range, unit.
pub fn markdown(table: &[KeyRange]) -> String {
    let mut s = String::from("| key | min | max | unit |\n|---|---|---|---|\n");
    for r in table {
        s += &format!(
            "| `{}` | {} | {} | {} |\n",
            r.key,
            fmt(r.min, r.integer),
            fmt(r.max, r.integer),
            r.unit
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct Inner {
        x_s: f64,
        n: u32,
        list: Vec<f64>,
    }
    #[derive(Serialize)]
    struct Outer {
        a: Inner,
    }

    #[test]
    fn ranges_find_keys_and_list_elements_and_name_the_first_outside() {
        let t = [
            real("a.x_s", 0.5, 2.0, "s"),
            int("a.n", 1, 4),
            real("a.list[*]", 0.0, 1.0, ""),
        ];
        let mut o = Outer {
            a: Inner {
                x_s: 0.5,
                n: 4,
                list: vec![0.0, 1.0],
            },
        };
        assert_eq!(check(&o, &t), Ok(()));
        o.a.list[1] = 1.5;
        assert_eq!(
            check(&o, &t),
            Err(KeyError::new(
                "a.list[1]".into(),
                "1.5".into(),
                "must be in 0..=1".into()
            ))
        );
        o.a.n = 5;
        assert_eq!(check(&o, &t).unwrap_err().key, "a.n");
        o.a.x_s = f64::NAN;
        assert_eq!(
            check(&o, &t).unwrap_err(),
            KeyError::new("a.x_s".into(), "NaN".into(), "must be in 0.5..=2 s".into())
        );
        assert!(markdown(&t).contains("| `a.x_s` | 0.5 | 2 | s |"));
    }
}
