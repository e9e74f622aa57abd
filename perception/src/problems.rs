//! Every bad setting of a configuration at once, each named by its key: what
//! the settings' `validate` and `problems` methods here, the node's and the
//! server's configurations collect, so that one edit fixes them all.

use std::fmt::Display;

/// The problems found so far, in the order they were checked.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Problems(Vec<String>);

impl Problems {
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Records `message`.
    pub fn push(&mut self, message: String) {
        self.0.push(message);
    }

    /// `name` must be finite and `ok`: "`name` must be a finite number
    /// `want`, not `v`".
    pub fn check(&mut self, name: &str, v: f64, ok: bool, want: &str) {
        if !(v.is_finite() && ok) {
            self.push(format!("{name} must be a finite number {want}, not {v}"));
        }
    }

    pub fn positive(&mut self, name: &str, v: f64) {
        self.check(name, v, v > 0.0, "> 0");
    }

    pub fn non_negative(&mut self, name: &str, v: f64) {
        self.check(name, v, v >= 0.0, "≥ 0");
    }

    pub fn at_least_one(&mut self, name: &str, v: usize) {
        if v < 1 {
            self.push(format!("{name} must be at least 1"));
        }
    }

    #[must_use]
    pub fn into_vec(self) -> Vec<String> {
        self.0
    }

    /// `Ok` with none, else every problem joined by "; " (one line, as a
    /// node's `[perception]` table is reported under one key).
    ///
    /// # Errors
    /// When any problem was recorded.
    pub fn into_result(self) -> Result<(), String> {
        if self.0.is_empty() {
            Ok(())
        } else {
            Err(self.0.join("; "))
        }
    }
}

/// A configuration's problems for a person: one as it is, several as
/// "N problems:" and a line each.
#[must_use]
pub fn listed<P: Display>(problems: &[P]) -> String {
    match problems {
        [one] => one.to_string(),
        many => {
            let mut out = format!("{} problems:", many.len());
            for p in many {
                out.push_str(&format!("\n  - {p}"));
            }
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn problems_are_kept_in_order_and_listed() {
        let mut p = Problems::new();
        p.positive("a", 1.0);
        p.non_negative("b", 0.0);
        p.at_least_one("c", 1);
        assert_eq!(p.clone().into_result(), Ok(()));
        p.positive("gate_m", 0.0);
        p.non_negative("d", f64::NAN);
        p.check("e", 1.0, false, "≥ f");
        p.at_least_one("hits", 0);
        let v = p.clone().into_vec();
        assert_eq!(
            v,
            [
                "gate_m must be a finite number > 0, not 0",
                "d must be a finite number ≥ 0, not NaN",
                "e must be a finite number ≥ f, not 1",
                "hits must be at least 1",
            ]
        );
        assert_eq!(p.into_result(), Err(v.join("; ")));
        assert_eq!(listed(&v[..1]), v[0]);
        assert_eq!(
            listed(&v[..2]),
            format!("2 problems:\n  - {}\n  - {}", v[0], v[1])
        );
    }
}
