//! Time-varying source values: a step, a ramp, a sine or a piecewise-linear
//! table, each a function of time alone, in the source's own unit (volts for
//! a voltage source, newton metres for a torque, ...).
//!
//! A waveform drives one input of a [`System`](super::simulate::System): it is
//! evaluated at every stage time of the integrator, so it is not held over a
//! step. Discontinuities (the step, a table's corners) are integrated across
//! as any fixed-step scheme integrates them: exactly at a step boundary when
//! the switching time is one, else with a local error of the step's order.

/// A source value as a function of time, SI units, times in seconds.
#[derive(Debug, Clone, PartialEq)]
pub enum Waveform {
    /// `before` until `at`, `after` from `at` on.
    Step {
        /// Switching time, s.
        at: f64,
        /// Value before.
        before: f64,
        /// Value from `at` on.
        after: f64,
    },
    /// `from` until `t0`, linear to `to` at `t1`, `to` after.
    Ramp {
        /// Start of the ramp, s.
        t0: f64,
        /// End of the ramp, s (after `t0`).
        t1: f64,
        /// Value up to `t0`.
        from: f64,
        /// Value from `t1` on.
        to: f64,
    },
    /// `offset + amplitude sin(2 pi frequency t + phase)`.
    Sine {
        /// Amplitude.
        amplitude: f64,
        /// Frequency, Hz.
        frequency: f64,
        /// Phase, rad.
        phase: f64,
        /// Offset.
        offset: f64,
    },
    /// Linear between the points `(t[k], v[k])`, held at the first value
    /// before the first time and at the last value after the last.
    Table {
        /// Times, s, strictly increasing.
        t: Vec<f64>,
        /// Values, one per time.
        v: Vec<f64>,
    },
}

impl Waveform {
    /// The value at time `t`.
    pub fn at(&self, t: f64) -> f64 {
        match self {
            Waveform::Step { at, before, after } => {
                if t < *at {
                    *before
                } else {
                    *after
                }
            }
            Waveform::Ramp { t0, t1, from, to } => {
                if t <= *t0 {
                    *from
                } else if t >= *t1 {
                    *to
                } else {
                    from + (to - from) * (t - t0) / (t1 - t0)
                }
            }
            Waveform::Sine {
                amplitude,
                frequency,
                phase,
                offset,
            } => offset + amplitude * (std::f64::consts::TAU * frequency * t + phase).sin(),
            Waveform::Table { t: ts, v } => {
                // `check` refuses these; built unchecked, the value is NaN,
                // which a run reports as a non-finite sample, not a panic.
                if ts.is_empty() || ts.len() != v.len() {
                    return f64::NAN;
                }
                let k = ts.partition_point(|&x| x <= t);
                if k == 0 {
                    v[0]
                } else if k == ts.len() {
                    v[ts.len() - 1]
                } else {
                    let (a, b) = (k - 1, k);
                    v[a] + (v[b] - v[a]) * (t - ts[a]) / (ts[b] - ts[a])
                }
            }
        }
    }

    /// Checks the numbers: all finite, a ramp's end after its start, a
    /// table non-empty with one value per strictly increasing time. The
    /// error names the field.
    pub fn check(&self) -> Result<(), WaveformError> {
        let finite = |name: &str, x: f64| {
            if x.is_finite() {
                Ok(())
            } else {
                Err(WaveformError::NotFinite {
                    field: name.to_owned(),
                    value: x,
                })
            }
        };
        match self {
            Waveform::Step { at, before, after } => {
                finite("at", *at)?;
                finite("before", *before)?;
                finite("after", *after)
            }
            Waveform::Ramp { t0, t1, from, to } => {
                finite("t0", *t0)?;
                finite("t1", *t1)?;
                finite("from", *from)?;
                finite("to", *to)?;
                if t1 <= t0 {
                    return Err(WaveformError::RampOrder { t0: *t0, t1: *t1 });
                }
                Ok(())
            }
            Waveform::Sine {
                amplitude,
                frequency,
                phase,
                offset,
            } => {
                finite("amplitude", *amplitude)?;
                finite("frequency", *frequency)?;
                finite("phase", *phase)?;
                finite("offset", *offset)
            }
            Waveform::Table { t, v } => {
                if t.is_empty() {
                    return Err(WaveformError::EmptyTable);
                }
                if t.len() != v.len() {
                    return Err(WaveformError::TableLengths {
                        times: t.len(),
                        values: v.len(),
                    });
                }
                for (k, (&tk, &vk)) in t.iter().zip(v).enumerate() {
                    finite(&format!("t[{k}]"), tk)?;
                    finite(&format!("v[{k}]"), vk)?;
                    if k > 0 && tk <= t[k - 1] {
                        return Err(WaveformError::TableOrder {
                            k,
                            t: tk,
                            before: t[k - 1],
                        });
                    }
                }
                Ok(())
            }
        }
    }
}

/// A waveform whose numbers cannot be used, naming the field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WaveformError {
    /// A number that is not finite.
    #[error("`{field}` is {value}, not a finite number")]
    NotFinite {
        /// The field, e.g. `at` or `t[3]`.
        field: String,
        /// Its value.
        value: f64,
    },
    /// A ramp that ends before it starts.
    #[error("`t1` ({t1} s) must be after `t0` ({t0} s)")]
    RampOrder {
        /// Start, s.
        t0: f64,
        /// End, s.
        t1: f64,
    },
    /// A table with no point.
    #[error("`t` is empty: a table needs at least one point")]
    EmptyTable,
    /// A table with a value per time missing.
    #[error("`t` has {times} times but `v` has {values} values")]
    TableLengths {
        /// Times.
        times: usize,
        /// Values.
        values: usize,
    },
    /// Table times that do not increase.
    #[error("`t` must increase strictly: t[{k}] = {t} s follows t[{}] = {before} s", .k - 1)]
    TableOrder {
        /// The index.
        k: usize,
        /// Its time, s.
        t: f64,
        /// The time before, s.
        before: f64,
    },
}
