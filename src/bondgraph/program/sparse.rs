//! Sparse elimination of an implicit system, ordered at compile time.
//!
//! The dense form of the implicit system costs `n^2` per evaluation to
//! assemble and `n^3 / 3` to factor, and its forms carry a coefficient on
//! every unknown a signal depends on: on a chain of bodies, every body's
//! accelerations on all its ancestors' unknowns, which is forming the mass
//! matrix. The lowering can instead cut a form wider than a set width into
//! a fresh unknown `w = L(z)` (its own row, coefficient 1 on its diagonal),
//! so every form stays narrow and the system stays sparse. This module
//! solves that sparse system `A z = b`, `A = 1 - C`:
//!
//! - **Order.** Greedy minimum degree on the symmetrised pattern of `A`
//!   (Tinney and Walker's scheme 2). On the system of a tree it eliminates
//!   from the leaves inward, which makes no fill beyond each body's parent:
//!   the articulated-body recursion, found from the pattern alone.
//! - **Symbolic factorisation, once.** The elimination is simulated on the
//!   pattern (`O(sum over pivots of rows x columns)`), every entry of the
//!   factors gets a slot, and the numeric elimination becomes flat lists of
//!   slot indices: per pivot, the rows below it, the columns right of it and
//!   the target slot of every update.
//! - **Static diagonal pivots, checked.** A pivot smaller than
//!   [`PIVOT_TOL`] times its row's largest entry (as assembled) makes the
//!   solve report failure, and the caller falls back to dense partial-pivoting
//!   LU of the same system, so a pose where the static order is poor costs
//!   time, never a wrong answer.
//!
//! Nothing here knows what the unknowns are: the order comes from the
//! pattern, the pivots from the values.

use std::collections::{BTreeSet, HashMap};

/// A pivot counts as zero below this fraction of its row's largest entry.
pub(super) const PIVOT_TOL: f64 = 1e-12;

/// One pivot's step of the elimination.
#[derive(Clone, Debug)]
struct Step {
    /// The pivot's unknown.
    p: u32,
    /// The pivot's slot.
    kk: u32,
    /// Rows below: `(row, slot of (row, p))`, in `rows[r0..r1]`.
    r: (u32, u32),
    /// Columns right: `(column, slot of (p, column))`, in `cols[c0..c1]`.
    c: (u32, u32),
    /// Start of this pivot's update targets in `targets`: row-major over
    /// its rows and columns.
    t: u32,
}

/// The compiled elimination of one sparse pattern.
#[derive(Clone, Debug)]
pub(super) struct Sparse {
    n: usize,
    steps: Vec<Step>,
    rows: Vec<(u32, u32)>,
    cols: Vec<(u32, u32)>,
    targets: Vec<u32>,
    /// The slot of each assembled entry, in the order given.
    entry_slot: Vec<u32>,
    /// The slot of each diagonal.
    diag_slot: Vec<u32>,
    /// Each assembled slot's row (for the rows' scales).
    slot_row: Vec<u32>,
    /// Slots of the pattern before fill (the assembled ones come first).
    n_assembled: usize,
    slots: usize,
}

/// What one sparse solve needs to write.
#[derive(Clone, Debug, Default)]
pub(super) struct SparseWork {
    v: Vec<f64>,
    scale: Vec<f64>,
}

impl Sparse {
    /// The elimination of the `n x n` pattern of `entries` (row, column),
    /// every diagonal present; `konst[k]` is entry `k`'s coefficient when it
    /// is a compile-time constant.
    ///
    /// The elimination is simulated on those constants too, with the
    /// run-time operations in the run-time order (so a constant here is the
    /// run-time value, bit for bit): a diagonal that is the constant zero
    /// at its turn is no pivot. Such zeros are structural, not bad luck: an
    /// unknown whose row passes another unknown through with coefficient 1
    /// (a unit pair of the junction structure), or a cut whose diagonal the
    /// elimination of its unit partner cancels exactly (`1 - 1 * 1 / 1`).
    ///
    /// Greedy minimum degree is a heuristic whose ties decide much: three
    /// tie-breaks are simulated (the lowest index, the farthest from a
    /// pseudo-peripheral node, the highest index) and the order with the
    /// fewest counted operations is kept. Each costs `O(n^2)` for the
    /// pivot searches plus the fill it simulates.
    pub(super) fn new(n: usize, entries: &[(u32, u32)], konst: &[Option<f64>]) -> Sparse {
        [Ties::Lowest, Ties::Farthest, Ties::Highest]
            .into_iter()
            .map(|t| Sparse::ordered(n, entries, konst, t))
            .min_by_key(Sparse::flops)
            .expect("three orders")
    }

    fn ordered(n: usize, entries: &[(u32, u32)], konst: &[Option<f64>], ties: Ties) -> Sparse {
        let mut slot_of: HashMap<(u32, u32), u32> = HashMap::new();
        let mut slot_row = Vec::new();
        fn add(
            slot_of: &mut HashMap<(u32, u32), u32>,
            key: (u32, u32),
            slot_row: &mut Vec<u32>,
        ) -> u32 {
            let next = slot_of.len() as u32;
            *slot_of.entry(key).or_insert_with(|| {
                slot_row.push(key.0);
                next
            })
        }
        let diag_slot: Vec<u32> = (0..n as u32)
            .map(|i| add(&mut slot_of, (i, i), &mut slot_row))
            .collect();
        let entry_slot: Vec<u32> = entries
            .iter()
            .map(|&e| add(&mut slot_of, e, &mut slot_row))
            .collect();
        let n_assembled = slot_row.len();
        // Row and column patterns, and the symmetrised graph for the order.
        let mut row_pat: Vec<BTreeSet<u32>> = vec![BTreeSet::new(); n];
        let mut col_pat: Vec<BTreeSet<u32>> = vec![BTreeSet::new(); n];
        let mut adj: Vec<BTreeSet<u32>> = vec![BTreeSet::new(); n];
        for &(i, j) in entries {
            if i != j {
                row_pat[i as usize].insert(j);
                col_pat[j as usize].insert(i);
                adj[i as usize].insert(j);
                adj[j as usize].insert(i);
            }
        }
        let level = levels(&adj);
        let mut done = vec![false; n];
        // Each slot's value when constant, assembled as `solve` does.
        let mut val: Vec<Option<f64>> = vec![Some(0.0); slot_of.len()];
        for &d in &diag_slot {
            val[d as usize] = Some(1.0);
        }
        for (&slot, &c) in entry_slot.iter().zip(konst) {
            let v = &mut val[slot as usize];
            *v = match (*v, c) {
                (Some(a), Some(c)) => Some(a - c),
                _ => None,
            };
        }
        let mut steps = Vec::with_capacity(n);
        let (mut rows, mut cols, mut targets) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..n {
            // Minimum degree among the nonzero diagonals, ties to the lowest
            // index: O(n) per pivot. (A zero diagonal left alone is taken
            // last; its solve then fails and falls back to dense.)
            let p = (0..n)
                .filter(|&i| !done[i])
                .min_by_key(|&i| {
                    let tie = match ties {
                        Ties::Lowest => i,
                        Ties::Farthest => (u32::MAX - level[i]) as usize,
                        Ties::Highest => n - i,
                    };
                    (
                        val[diag_slot[i] as usize] == Some(0.0),
                        adj[i].len(),
                        tie,
                        i,
                    )
                })
                .expect("a pivot is left");
            let d = val[diag_slot[p] as usize];
            done[p] = true;
            let below: Vec<u32> = col_pat[p].iter().copied().collect();
            let right: Vec<u32> = row_pat[p].iter().copied().collect();
            let r0 = rows.len() as u32;
            for &i in &below {
                rows.push((i, slot_of[&(i, p as u32)]));
            }
            let c0 = cols.len() as u32;
            for &j in &right {
                cols.push((j, slot_of[&(p as u32, j)]));
            }
            let t = targets.len() as u32;
            for &i in &below {
                let ik = slot_of[&(i, p as u32)] as usize;
                let l = match (val[ik], d) {
                    (Some(a), Some(d)) => Some(a * (1.0 / d)),
                    _ => None,
                };
                val[ik] = l;
                for &j in &right {
                    let s = add(&mut slot_of, (i, j), &mut slot_row) as usize;
                    if s == val.len() {
                        val.push(Some(0.0));
                    }
                    let pj = slot_of[&(p as u32, j)] as usize;
                    val[s] = match (val[s], l, val[pj]) {
                        (Some(a), Some(l), Some(b)) => Some(a - l * b),
                        _ => None,
                    };
                    targets.push(s as u32);
                    if i != j {
                        row_pat[i as usize].insert(j);
                        col_pat[j as usize].insert(i);
                    }
                }
            }
            steps.push(Step {
                p: p as u32,
                kk: diag_slot[p],
                r: (r0, rows.len() as u32),
                c: (c0, cols.len() as u32),
                t,
            });
            // Eliminated: out of every remaining pattern.
            for i in std::mem::take(&mut col_pat[p]) {
                row_pat[i as usize].remove(&(p as u32));
            }
            for j in std::mem::take(&mut row_pat[p]) {
                col_pat[j as usize].remove(&(p as u32));
            }
            let nb: Vec<u32> = adj[p].iter().copied().collect();
            for &a in &nb {
                adj[a as usize].remove(&(p as u32));
                for &b in &nb {
                    if a != b {
                        adj[a as usize].insert(b);
                    }
                }
            }
        }
        let slots = slot_of.len();
        Sparse {
            n,
            steps,
            rows,
            cols,
            targets,
            entry_slot,
            diag_slot,
            slot_row,
            n_assembled,
            slots,
        }
    }

    /// A workspace for [`Sparse::solve`].
    pub(super) fn work(&self) -> SparseWork {
        SparseWork {
            v: vec![0.0; self.slots],
            scale: vec![0.0; self.n],
        }
    }

    /// Additions, multiplications and divisions of one solve (assembly
    /// apart).
    pub(super) fn flops(&self) -> usize {
        let mut f = 0;
        for s in &self.steps {
            let nr = (s.r.1 - s.r.0) as usize;
            let nc = (s.c.1 - s.c.0) as usize;
            // 1 / d, l = a (1 / d), b -= l b_p, the updates, back
            // substitution.
            f += 1 + nr + 2 * nr + 2 * nr * nc + 2 * nc + 1;
        }
        f
    }

    /// Entries of the factors (the pattern with its fill).
    pub(super) fn slots(&self) -> usize {
        self.slots
    }

    /// Solves `(1 - C) z = b` in place of `b`, `C`'s entries given in the
    /// order of the pattern by `coeff(k)`. Returns false (`b` then holds
    /// nothing useful) when a pivot is too small for the static order.
    pub(super) fn solve(
        &self,
        w: &mut SparseWork,
        coeff: impl Fn(usize) -> f64,
        b: &mut [f64],
    ) -> bool {
        let v = &mut w.v;
        v.fill(0.0);
        for &d in &self.diag_slot {
            v[d as usize] = 1.0;
        }
        for (k, &s) in self.entry_slot.iter().enumerate() {
            v[s as usize] -= coeff(k);
        }
        w.scale.fill(0.0);
        for (s, &row) in self.slot_row[..self.n_assembled].iter().enumerate() {
            let a = v[s].abs();
            if a > w.scale[row as usize] {
                w.scale[row as usize] = a;
            }
        }
        for s in &self.steps {
            let d = v[s.kk as usize];
            // NaN fails too.
            let large_enough = d.abs() > PIVOT_TOL * w.scale[s.p as usize];
            if !large_enough {
                return false;
            }
            let bp = b[s.p as usize];
            // One division per pivot and a product per row below it: a
            // division per row was 16 % of this function in a profile of
            // the G1 humanoid (its latency, on each row's chain). `ordered`
            // simulates the same operations on the constants.
            let inv = 1.0 / d;
            let cols = &self.cols[s.c.0 as usize..s.c.1 as usize];
            let mut t = s.t as usize;
            for &(i, ik) in &self.rows[s.r.0 as usize..s.r.1 as usize] {
                let l = v[ik as usize] * inv;
                v[ik as usize] = l;
                b[i as usize] -= l * bp;
                for &(_, pj) in cols {
                    let target = self.targets[t] as usize;
                    v[target] -= l * v[pj as usize];
                    t += 1;
                }
            }
        }
        self.back_substitute(v, b);
        true
    }

    /// Solves the system [`Sparse::solve`] last factored in `w` (it
    /// returned true) for another right-hand side, in place of `b`: the
    /// same operations on `b` in the same order as that solve's, so a
    /// right-hand side equal to the one it was given comes out with the
    /// same bits. `O(entries of the factors)`, no factoring.
    pub(super) fn resolve(&self, w: &SparseWork, b: &mut [f64]) {
        let v = &w.v;
        for s in &self.steps {
            let bp = b[s.p as usize];
            for &(i, ik) in &self.rows[s.r.0 as usize..s.r.1 as usize] {
                b[i as usize] -= v[ik as usize] * bp;
            }
        }
        self.back_substitute(v, b);
    }

    fn back_substitute(&self, v: &[f64], b: &mut [f64]) {
        for s in self.steps.iter().rev() {
            let mut acc = b[s.p as usize];
            for &(j, pj) in &self.cols[s.c.0 as usize..s.c.1 as usize] {
                acc -= v[pj as usize] * b[j as usize];
            }
            b[s.p as usize] = acc / v[s.kk as usize];
        }
    }
}

/// How the minimum-degree order breaks ties.
#[derive(Clone, Copy)]
enum Ties {
    Lowest,
    Farthest,
    Highest,
}

/// Each node's breadth-first distance from a pseudo-peripheral node of its
/// component (George and Liu: from any node, restart at the farthest found
/// until the eccentricity stops growing).
fn levels(adj: &[BTreeSet<u32>]) -> Vec<u32> {
    let n = adj.len();
    let mut level = vec![u32::MAX; n];
    let bfs = |start: usize, level: &mut Vec<u32>| -> (usize, u32, Vec<usize>) {
        let mut seen = vec![start];
        level[start] = 0;
        let mut k = 0;
        while k < seen.len() {
            let a = seen[k];
            for &b in &adj[a] {
                if level[b as usize] == u32::MAX {
                    level[b as usize] = level[a] + 1;
                    seen.push(b as usize);
                }
            }
            k += 1;
        }
        let far = *seen.last().expect("the start");
        (far, level[far], seen)
    };
    for root in 0..n {
        if level[root] != u32::MAX {
            continue;
        }
        let (mut far, mut ecc, mut comp) = bfs(root, &mut level);
        for _ in 0..4 {
            for &c in &comp {
                level[c] = u32::MAX;
            }
            let (f2, e2, c2) = bfs(far, &mut level);
            comp = c2;
            if e2 <= ecc {
                break;
            }
            (far, ecc) = (f2, e2);
        }
    }
    level
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `(1 - C) z = b` for a random sparse `C` with a dominant diagonal,
    /// against the dense product.
    #[test]
    fn solves_a_sparse_system_and_orders_a_chain_from_its_leaf() {
        // A chain 0 - 1 - 2 - 3 - 4 (tridiagonal) with extra entries.
        let n = 5;
        let c: Vec<(u32, u32, f64)> = vec![
            (0, 1, 0.3),
            (1, 0, -0.2),
            (1, 2, 0.25),
            (2, 1, 0.1),
            (2, 3, -0.4),
            (3, 2, 0.2),
            (3, 4, 0.3),
            (4, 3, -0.1),
            (2, 2, 0.5),
        ];
        let pattern: Vec<(u32, u32)> = c.iter().map(|&(i, j, _)| (i, j)).collect();
        let sp = Sparse::new(n, &pattern, &[None; 9]);
        // Leaf first: a chain's ends have degree 1.
        assert!(sp.steps[0].p == 0 || sp.steps[0].p == 4);
        // No fill on a tridiagonal pattern.
        assert_eq!(
            sp.slots(),
            n + pattern.len() - 1,
            "the (2,2) entry shares its slot"
        );
        let mut w = sp.work();
        let rhs = [1.0, -2.0, 0.5, 3.0, -1.0];
        let mut z = rhs;
        assert!(sp.solve(&mut w, |k| c[k].2, &mut z));
        for i in 0..n {
            let mut ax = z[i];
            for &(r, col, v) in &c {
                if r as usize == i {
                    ax -= v * z[col as usize];
                }
            }
            assert!(
                (ax - rhs[i]).abs() < 1e-14,
                "row {i}: {ax} against {}",
                rhs[i]
            );
        }
    }

    #[test]
    fn a_diagonal_known_to_be_zero_is_not_taken_as_a_pivot() {
        // 1 - C = [[0, 1], [1, 1]]: the first diagonal is the constant zero
        // (its row passes its own unknown through with coefficient 1), so
        // the order takes unknown 1 first, which fills it with -1.
        let c = [(0u32, 0u32, 1.0), (0, 1, -1.0), (1, 0, -1.0)];
        let pattern: Vec<(u32, u32)> = c.iter().map(|&(i, j, _)| (i, j)).collect();
        let konst: Vec<Option<f64>> = c.iter().map(|&(_, _, v)| Some(v)).collect();
        let sp = Sparse::new(2, &pattern, &konst);
        assert_eq!(sp.steps[0].p, 1);
        let mut w = sp.work();
        let mut z = [1.0, 2.0];
        assert!(sp.solve(&mut w, |k| c[k].2, &mut z));
        // z1 = 1 and z0 + z1 = 2.
        assert_eq!(z, [1.0, 1.0]);
        // Without the constants the lowest index goes first, and fails.
        let blind = Sparse::new(2, &pattern, &[None; 3]);
        let mut z = [1.0, 2.0];
        assert!(!blind.solve(&mut w, |k| c[k].2, &mut z));
    }

    #[test]
    fn a_zero_pivot_is_reported_not_divided_by() {
        // 1 - C = [[0, 1], [1, 0]]: regular, but both diagonal pivots are 0.
        let c = [(0u32, 0u32, 1.0), (1, 1, 1.0), (0, 1, -1.0), (1, 0, -1.0)];
        let pattern: Vec<(u32, u32)> = c.iter().map(|&(i, j, _)| (i, j)).collect();
        let sp = Sparse::new(2, &pattern, &[None; 4]);
        let mut w = sp.work();
        let mut b = [1.0, 2.0];
        assert!(!sp.solve(&mut w, |k| c[k].2, &mut b));
    }
}
