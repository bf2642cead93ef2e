//! Forward-mode dual numbers: a value and its derivative along one direction.
//!
//! Modulus functions of MTFs and MGYs are written once over [`Dual`]; the
//! engine evaluates them with the displacement states' rates as tangents, so
//! `d/dt m(q(t), t)` comes out exact, with no finite differences.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// A number `v + d eps` with `eps^2 = 0`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Dual {
    /// The value.
    pub v: f64,
    /// The derivative along the chosen direction.
    pub d: f64,
}

impl Dual {
    /// A constant (zero derivative).
    pub const fn constant(v: f64) -> Dual {
        Dual { v, d: 0.0 }
    }
    /// A value with its derivative.
    pub const fn new(v: f64, d: f64) -> Dual {
        Dual { v, d }
    }
    /// Sine.
    pub fn sin(self) -> Dual {
        Dual::new(self.v.sin(), self.d * self.v.cos())
    }
    /// Cosine.
    pub fn cos(self) -> Dual {
        Dual::new(self.v.cos(), -self.d * self.v.sin())
    }
    /// Square root.
    pub fn sqrt(self) -> Dual {
        let s = self.v.sqrt();
        Dual::new(s, self.d / (2.0 * s))
    }
    /// Exponential.
    pub fn exp(self) -> Dual {
        let e = self.v.exp();
        Dual::new(e, self.d * e)
    }
    /// Integer power.
    pub fn powi(self, n: i32) -> Dual {
        Dual::new(self.v.powi(n), self.d * f64::from(n) * self.v.powi(n - 1))
    }
}

impl From<f64> for Dual {
    fn from(v: f64) -> Dual {
        Dual::constant(v)
    }
}

impl Add for Dual {
    type Output = Dual;
    fn add(self, o: Dual) -> Dual {
        Dual::new(self.v + o.v, self.d + o.d)
    }
}
impl Sub for Dual {
    type Output = Dual;
    fn sub(self, o: Dual) -> Dual {
        Dual::new(self.v - o.v, self.d - o.d)
    }
}
impl Mul for Dual {
    type Output = Dual;
    fn mul(self, o: Dual) -> Dual {
        Dual::new(self.v * o.v, self.d * o.v + self.v * o.d)
    }
}
impl Div for Dual {
    type Output = Dual;
    fn div(self, o: Dual) -> Dual {
        Dual::new(self.v / o.v, (self.d * o.v - self.v * o.d) / (o.v * o.v))
    }
}
impl Neg for Dual {
    type Output = Dual;
    fn neg(self) -> Dual {
        Dual::new(-self.v, -self.d)
    }
}
impl Add<f64> for Dual {
    type Output = Dual;
    fn add(self, o: f64) -> Dual {
        Dual::new(self.v + o, self.d)
    }
}
impl Sub<f64> for Dual {
    type Output = Dual;
    fn sub(self, o: f64) -> Dual {
        Dual::new(self.v - o, self.d)
    }
}
impl Mul<f64> for Dual {
    type Output = Dual;
    fn mul(self, o: f64) -> Dual {
        Dual::new(self.v * o, self.d * o)
    }
}
impl Mul<Dual> for f64 {
    type Output = Dual;
    fn mul(self, o: Dual) -> Dual {
        o * self
    }
}
impl Div<f64> for Dual {
    type Output = Dual;
    fn div(self, o: f64) -> Dual {
        Dual::new(self.v / o, self.d / o)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn product_and_chain_rules_are_exact() {
        let x = Dual::new(0.7, 1.0);
        let y = (x * x).sin() / (x + 2.0);
        let v = 0.7f64;
        let exact = (2.0 * v * (v * v).cos() * (v + 2.0) - (v * v).sin()) / ((v + 2.0) * (v + 2.0));
        assert!((y.d - exact).abs() < 1e-15);
        assert_eq!(x.sqrt().d, 0.5 / 0.7f64.sqrt());
    }
}
