//! State-space matrices of a linear model: `x' = A x + B u + g`,
//! `y = C x + D u + h`, with `y` the chosen bond signals.
//!
//! A model is linear when every law is linear, every TF and GY constant, and
//! every source a constant or an input; the matrices are then read off by
//! evaluating the model at unit states and inputs, which is exact.

use nalgebra::{DMatrix, DVector};

use super::compile::Model;
use super::graph::{Kind, Law, Modulus, Signal, Source, Variable};

/// Why a model has no state-space form.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("element `{element}` makes the model nonlinear or time-varying: {reason}")]
pub struct NotLinear {
    /// The element.
    pub element: String,
    /// Why.
    pub reason: &'static str,
}

/// The matrices, with the constant terms from constant sources.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    /// `n x n`.
    pub a: DMatrix<f64>,
    /// `n x m` (m inputs).
    pub b: DMatrix<f64>,
    /// `p x n` (p outputs).
    pub c: DMatrix<f64>,
    /// `p x m`.
    pub d: DMatrix<f64>,
    /// Rate offset from constant sources.
    pub g: DVector<f64>,
    /// Output offset from constant sources.
    pub h: DVector<f64>,
}

/// The state-space form of a linear model, with outputs `outputs`.
pub fn state_space(model: &Model, outputs: &[Signal]) -> Result<StateSpace, NotLinear> {
    for el in model.graph().elements() {
        let reason = match &el.kind {
            Kind::R(Law::Nonlinear(_))
            | Kind::C(Law::Nonlinear(_))
            | Kind::I(Law::Nonlinear(_)) => Some("nonlinear law"),
            Kind::Tf(Modulus::Modulated { .. }) | Kind::Gy(Modulus::Modulated { .. }) => {
                Some("modulated modulus")
            }
            Kind::Se(Source::Time(_)) | Kind::Sf(Source::Time(_)) => Some("time-varying source"),
            _ => None,
        };
        if let Some(reason) = reason {
            return Err(NotLinear {
                element: el.name.clone(),
                reason,
            });
        }
    }
    let (n, m, p) = (model.n_states(), model.n_inputs(), outputs.len());
    let mut ws = model.workspace();
    let mut dx = vec![0.0; n];
    let read = |ws: &super::compile::Workspace, s: &Signal| match s.var {
        Variable::Effort => ws.effort(s.bond),
        Variable::Flow => ws.flow(s.bond),
    };
    let mut eval = |x: &[f64], u: &[f64], dx: &mut [f64]| -> (Vec<f64>, Vec<f64>) {
        // A linear model's implicit system is constant; a singular one has no
        // state-space form and shows up as NaN.
        if model.evaluate(&mut ws, 0.0, x, u, dx).is_err() {
            dx.fill(f64::NAN);
        }
        (dx.to_vec(), outputs.iter().map(|s| read(&ws, s)).collect())
    };
    let (g, h) = eval(&vec![0.0; n], &vec![0.0; m], &mut dx);
    let mut ss = StateSpace {
        a: DMatrix::zeros(n, n),
        b: DMatrix::zeros(n, m),
        c: DMatrix::zeros(p, n),
        d: DMatrix::zeros(p, m),
        g: DVector::from_vec(g.clone()),
        h: DVector::from_vec(h.clone()),
    };
    for k in 0..n + m {
        let mut x = vec![0.0; n];
        let mut u = vec![0.0; m];
        if k < n {
            x[k] = 1.0;
        } else {
            u[k - n] = 1.0;
        }
        let (r, y) = eval(&x, &u, &mut dx);
        for i in 0..n {
            let v = r[i] - g[i];
            if k < n {
                ss.a[(i, k)] = v
            } else {
                ss.b[(i, k - n)] = v
            }
        }
        for i in 0..p {
            let v = y[i] - h[i];
            if k < n {
                ss.c[(i, k)] = v
            } else {
                ss.d[(i, k - n)] = v
            }
        }
    }
    Ok(ss)
}
