//! The one dense solve of the linearly implicit Euler, shared by its two
//! implementations (the bond-graph engine's and the one over MuJoCo's
//! forward dynamics): neither knows of the other, both need
//! `tau = -D y` with `(I + h G D) y = b` at every step, `G` the `k x k`
//! inverse inertias of the implicit joints (or dissipators), `D` their
//! slopes.

/// Reused buffers for [`DampingSolver::solve`]: a step allocates nothing.
#[derive(Debug, Clone, Default)]
pub struct DampingSolver {
    a: Vec<f64>,
    w: Vec<f64>,
    root: Vec<f64>,
}

/// Relative asymmetry `|G_ij - G_ji| / sqrt(G_ii G_jj)` up to which `G`
/// counts as symmetric: what computing the two entries along different
/// paths (two responses, two solves) leaves in round-off, with room; a
/// physically non-collocated pair departs by far more.
pub const SYMMETRY_TOL: f64 = 1e-9;

impl DampingSolver {
    /// A solver with no buffers yet.
    pub fn new() -> DampingSolver {
        DampingSolver::default()
    }

    /// The correction efforts `tau = -D y` of `(I + h G D) y = b`, `G_ij`
    /// given by `g(i, j)`, `D = diag(d)`, into `tau`; false when the system
    /// is singular or the result not finite.
    ///
    /// Where `G` is symmetric (to [`SYMMETRY_TOL`]) and every `d_j >= 0`,
    /// as for collocated dissipators (a joint's damping and the torque on
    /// the same joint: `G` is then a block of a mass matrix's inverse), the
    /// system is solved through the symmetric positive definite
    /// `B = I + h D^1/2 G D^1/2`: `B w = D^1/2 b` by Cholesky, and
    /// `tau = -D^1/2 w` (since `w = D^1/2 y`), `k^3 / 3` operations. Else,
    /// or where that Cholesky meets a pivot that is not positive, by LU
    /// with partial pivoting of `I + h G D` ([`lu_solve`]), `2 k^3 / 3`.
    pub fn solve(
        &mut self,
        h: f64,
        g: impl Fn(usize, usize) -> f64,
        d: &[f64],
        b: &[f64],
        tau: &mut [f64],
    ) -> bool {
        let k = d.len();
        assert_eq!(b.len(), k, "right-hand side length");
        assert_eq!(tau.len(), k, "effort vector length");
        let symmetric = d.iter().all(|&v| v >= 0.0 && v.is_finite())
            && (0..k).all(|i| {
                (0..i).all(|j| {
                    let (p, q) = (g(i, j), g(j, i));
                    (p - q).abs() <= SYMMETRY_TOL * (g(i, i) * g(j, j)).abs().sqrt()
                })
            });
        if symmetric && self.symmetric(h, &g, d, b, tau) {
            return true;
        }
        self.general(h, &g, d, b, tau)
    }

    /// The buffers sized for `k` (their capacity kept between steps).
    fn sized(&mut self, k: usize) {
        self.a.resize(k * k, 0.0);
        self.w.resize(k, 0.0);
        self.root.resize(k, 0.0);
    }

    fn symmetric(
        &mut self,
        h: f64,
        g: &impl Fn(usize, usize) -> f64,
        d: &[f64],
        b: &[f64],
        tau: &mut [f64],
    ) -> bool {
        let k = d.len();
        self.sized(k);
        let (a, w, root) = (&mut self.a, &mut self.w, &mut self.root);
        for (r, v) in root.iter_mut().zip(d) {
            *r = v.sqrt();
        }
        // The lower triangle, column-major: column `j` is
        // `a[j * k + j..(j + 1) * k]`, so every update below is a
        // contiguous multiply-subtract the compiler can vectorise.
        for j in 0..k {
            for i in j..k {
                let gij = 0.5 * (g(i, j) + g(j, i));
                let v = h * root[i] * gij * root[j];
                a[j * k + i] = if i == j { 1.0 + v } else { v };
            }
        }
        // Right-looking Cholesky in place, a = L L^T.
        for j in 0..k {
            let (done, rest) = a.split_at_mut((j + 1) * k);
            let col = &mut done[j * k + j..];
            let s = col[0];
            if s.is_nan() || s <= 0.0 {
                return false;
            }
            let l = s.sqrt();
            col[0] = l;
            for v in &mut col[1..] {
                *v /= l;
            }
            let below = &col[1..];
            for (c, f) in below.iter().enumerate() {
                if *f == 0.0 {
                    continue;
                }
                let target = &mut rest[c * k + j + 1 + c..(c + 1) * k];
                for (t, v) in target.iter_mut().zip(&below[c..]) {
                    *t -= f * v;
                }
            }
        }
        for (wi, (r, bi)) in w.iter_mut().zip(root.iter().zip(b)) {
            *wi = r * bi;
        }
        for j in 0..k {
            let col = &a[j * k + j..(j + 1) * k];
            let wj = w[j] / col[0];
            w[j] = wj;
            for (t, v) in w[j + 1..].iter_mut().zip(&col[1..]) {
                *t -= v * wj;
            }
        }
        for j in (0..k).rev() {
            let col = &a[j * k + j..(j + 1) * k];
            let mut v = w[j];
            for (l, x) in col[1..].iter().zip(&w[j + 1..]) {
                v -= l * x;
            }
            w[j] = v / col[0];
        }
        for ((t, r), v) in tau.iter_mut().zip(root.iter()).zip(w.iter()) {
            *t = -r * v;
        }
        tau.iter().all(|v| v.is_finite())
    }

    fn general(
        &mut self,
        h: f64,
        g: &impl Fn(usize, usize) -> f64,
        d: &[f64],
        b: &[f64],
        tau: &mut [f64],
    ) -> bool {
        let k = d.len();
        self.sized(k);
        let (a, y, rhs) = (&mut self.a, &mut self.w, &mut self.root);
        for i in 0..k {
            for j in 0..k {
                let v = h * g(i, j) * d[j];
                a[i * k + j] = if i == j { 1.0 + v } else { v };
            }
        }
        rhs.copy_from_slice(b);
        if !lu_solve(a, k, rhs, y) {
            return false;
        }
        for ((t, dj), v) in tau.iter_mut().zip(d).zip(y.iter()) {
            *t = -dj * v;
        }
        tau.iter().all(|v| v.is_finite())
    }
}

/// Gaussian elimination with partial pivoting, `a y = b` for `n x n`
/// row-major `a` (`a` and `b` overwritten); false when singular.
/// A pivot counts as zero relative to the largest entry of its column, so
/// the test does not depend on the columns' units (the storage parameters
/// scale them: kilograms next to kilogram square metres).
pub fn lu_solve(a: &mut [f64], n: usize, b: &mut [f64], y: &mut [f64]) -> bool {
    // Each column's largest entry, kept in `y` until back substitution.
    for col in 0..n {
        y[col] = (0..n)
            .map(|r| a[r * n + col].abs())
            .fold(0.0f64, f64::max)
            .max(f64::MIN_POSITIVE);
    }
    for col in 0..n {
        let mut piv = col;
        for i in col + 1..n {
            if a[i * n + col].abs() > a[piv * n + col].abs() {
                piv = i;
            }
        }
        let p = a[piv * n + col].abs();
        if p.is_nan() || p <= 1e-14 * y[col] {
            return false;
        }
        if piv != col {
            for c in 0..n {
                a.swap(piv * n + c, col * n + c);
            }
            b.swap(piv, col);
        }
        let d = a[col * n + col];
        for r in col + 1..n {
            let f = a[r * n + col] / d;
            if f != 0.0 {
                for c in col..n {
                    a[r * n + c] -= f * a[col * n + c];
                }
                b[r] -= f * b[col];
            }
        }
    }
    for r in (0..n).rev() {
        let mut s = b[r];
        for c in r + 1..n {
            s -= a[r * n + c] * y[c];
        }
        y[r] = s / a[r * n + r];
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `(I + h G D) y = b` checked by its residual, `y = -tau / d`.
    fn residual(h: f64, g: &[f64], d: &[f64], b: &[f64], tau: &[f64]) -> f64 {
        let k = d.len();
        let y: Vec<f64> = tau.iter().zip(d).map(|(t, dj)| -t / dj).collect();
        (0..k)
            .map(|i| {
                let lhs: f64 = y[i] + (0..k).map(|j| h * g[i * k + j] * d[j] * y[j]).sum::<f64>();
                (lhs - b[i]).abs()
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn both_paths_solve_the_system() {
        // A symmetric positive definite G (a mass matrix's inverse) takes
        // the Cholesky path; the same G made asymmetric, or a negative
        // slope, the LU path; each solves the system to round-off, and the
        // two paths agree where both apply.
        let g = [2.0, 0.5, 0.1, 0.5, 1.5, 0.3, 0.1, 0.3, 1.0];
        let d = [40.0, 3.0, 700.0];
        let b = [0.3, -1.0, 2.0];
        let h = 1e-2;
        let mut s = DampingSolver::new();
        let mut sym = [0.0; 3];
        assert!(s.symmetric(h, &|i, j| g[i * 3 + j], &d, &b, &mut sym));
        let mut lu = [0.0; 3];
        assert!(s.general(h, &|i, j| g[i * 3 + j], &d, &b, &mut lu));
        assert!(residual(h, &g, &d, &b, &sym) < 1e-13);
        assert!(residual(h, &g, &d, &b, &lu) < 1e-13);
        for (p, q) in sym.iter().zip(&lu) {
            assert!((p - q).abs() <= 1e-12 * p.abs().max(1.0), "{p} {q}");
        }
        let mut tau = [0.0; 3];
        assert!(s.solve(h, |i, j| g[i * 3 + j], &d, &b, &mut tau));
        assert_eq!(tau, sym);
        let mut skew = g;
        skew[1] = 0.7;
        assert!(s.solve(h, |i, j| skew[i * 3 + j], &d, &b, &mut tau));
        assert!(residual(h, &skew, &d, &b, &tau) < 1e-13);
        let mut lu_skew = [0.0; 3];
        assert!(s.general(h, &|i, j| skew[i * 3 + j], &d, &b, &mut lu_skew));
        assert_eq!(tau, lu_skew);
        let neg = [40.0, -3.0, 700.0];
        assert!(s.solve(h, |i, j| g[i * 3 + j], &neg, &b, &mut tau));
        assert!(residual(h, &g, &neg, &b, &tau) < 1e-13);
    }

    #[test]
    fn a_singular_system_is_refused() {
        // I + h G D with h G D = -I on the first row and column: no
        // solution, and false rather than an infinity.
        let g = [-1.0, 0.0, 0.0, 1.0];
        let d = [1.0, 1.0];
        let mut tau = [0.0; 2];
        assert!(!DampingSolver::new().solve(1.0, |i, j| g[i * 2 + j], &d, &[1.0, 1.0], &mut tau));
    }
}
