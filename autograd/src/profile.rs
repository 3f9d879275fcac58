//! A per-op profile of forward and backward passes: calls, wall time and allocations per op name.
//!
//! [`profile`] runs a closure with profiling on for the calling thread and returns, for every op
//! name that was recorded, the calls, the wall time and the allocations of its forward and of its
//! backward rule. Times are wall-clock on the calling thread, so work an op hands to the rayon
//! pool is included.
//!
//! - **Forward**: an op's forward time is the time since the previous op was recorded (or since
//!   the profile, or the last [`region`], began), read when the op enters the graph through
//!   [`Var::from_op`](crate::Var::from_op). Forward values are computed just before that call, so
//!   this is the op's kernel plus the little glue before it (parameter handles, reshapes of views).
//! - **Backward**: each op's backward rule is timed exactly; summing the gradients of values used
//!   more than once is reported as `(grad accumulate)`.
//! - **Allocations** come from [`fathom_tensor::memory`] and are non-zero only in a binary
//!   that installs its counting allocator (the `fathom` CLI does).
//! - [`region`] times a named piece of non-op work (an optimizer step, say) as its own row.

use std::cell::RefCell;
use std::collections::HashMap;
use std::fmt;
use std::time::Instant;

use fathom_tensor::memory::{self, AllocCount};

/// Calls, time and allocations of one phase (forward or backward) of one op.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PhaseStats {
    /// Number of calls.
    pub calls: u64,
    /// Wall time in seconds.
    pub seconds: f64,
    /// Allocations made during those calls (by every thread).
    pub alloc: AllocCount,
}

impl PhaseStats {
    fn add(&mut self, seconds: f64, alloc: AllocCount) {
        self.calls += 1;
        self.seconds += seconds;
        self.alloc.allocations += alloc.allocations;
        self.alloc.bytes += alloc.bytes;
    }
}

/// The profile of one op name.
#[derive(Clone, Debug, PartialEq)]
pub struct OpProfile {
    /// The op's name ([`Op::name`](crate::Op::name)), a [`region`]'s name, or `(grad accumulate)`.
    pub op: &'static str,
    /// Its forward computations.
    pub forward: PhaseStats,
    /// Its backward rules.
    pub backward: PhaseStats,
}

impl OpProfile {
    /// Forward plus backward seconds.
    pub fn seconds(&self) -> f64 {
        self.forward.seconds + self.backward.seconds
    }
}

/// What [`profile`] measured: one row per op name, the most expensive first.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Profile {
    /// The rows, by decreasing total time.
    pub ops: Vec<OpProfile>,
    /// Wall time of the whole profiled closure, in seconds.
    pub total_seconds: f64,
    /// Allocations of the whole profiled closure.
    pub total_alloc: AllocCount,
}

impl Profile {
    /// The row of `op`, if it ran.
    pub fn get(&self, op: &str) -> Option<&OpProfile> {
        self.ops.iter().find(|r| r.op == op)
    }
}

struct State {
    rows: HashMap<&'static str, OpProfile>,
    mark: Instant,
    mark_alloc: AllocCount,
}

impl State {
    fn row(&mut self, op: &'static str) -> &mut OpProfile {
        self.rows.entry(op).or_insert_with(|| OpProfile {
            op,
            forward: PhaseStats::default(),
            backward: PhaseStats::default(),
        })
    }
}

thread_local! {
    static STATE: RefCell<Option<State>> = const { RefCell::new(None) };
}

/// Runs `f` with profiling on for this thread and returns its result and the profile.
///
/// Profiles do not nest: an inner call profiles its own closure and the outer one resumes after
/// it, without the inner rows.
pub fn profile<R>(f: impl FnOnce() -> R) -> (R, Profile) {
    let start = Instant::now();
    let start_alloc = memory::read();
    let outer = STATE.with(|s| {
        s.borrow_mut().replace(State {
            rows: HashMap::new(),
            mark: start,
            mark_alloc: start_alloc,
        })
    });
    let r = f();
    let state = STATE.with(|s| std::mem::replace(&mut *s.borrow_mut(), outer));
    let mut ops: Vec<OpProfile> = state
        .map(|s| s.rows.into_values().collect())
        .unwrap_or_default();
    ops.sort_by(|a, b| b.seconds().total_cmp(&a.seconds()).then(a.op.cmp(b.op)));
    let profile = Profile {
        ops,
        total_seconds: start.elapsed().as_secs_f64(),
        total_alloc: memory::read().since(start_alloc),
    };
    (r, profile)
}

/// True while [`profile`] runs on this thread.
pub fn is_active() -> bool {
    STATE.with(|s| s.borrow().is_some())
}

/// Called by `Var::from_op`: the time and allocations since the last mark are `op`'s forward.
pub(crate) fn record_forward(op: &'static str) {
    STATE.with(|s| {
        if let Some(st) = s.borrow_mut().as_mut() {
            let (now, alloc) = (Instant::now(), memory::read());
            let (secs, used) = (
                now.duration_since(st.mark).as_secs_f64(),
                alloc.since(st.mark_alloc),
            );
            st.row(op).forward.add(secs, used);
            st.mark = Instant::now();
            st.mark_alloc = memory::read();
        }
    });
}

/// Runs `f` and, while profiling, books its time and allocations as `op`'s backward.
pub(crate) fn time_backward<R>(op: &'static str, f: impl FnOnce() -> R) -> R {
    if !is_active() {
        return f();
    }
    let (t, a) = (Instant::now(), memory::read());
    let r = f();
    let (secs, used) = (t.elapsed().as_secs_f64(), memory::read().since(a));
    STATE.with(|s| {
        if let Some(st) = s.borrow_mut().as_mut() {
            st.row(op).backward.add(secs, used);
            // Backward work is not the next forward op's.
            st.mark = Instant::now();
            st.mark_alloc = memory::read();
        }
    });
    r
}

/// Runs `f` and, while profiling, books it as a row of its own named `name` (in the forward
/// columns), so that non-op work such as an optimizer step is neither lost nor charged to an op.
pub fn region<R>(name: &'static str, f: impl FnOnce() -> R) -> R {
    if !is_active() {
        return f();
    }
    // Whatever ran since the last op belongs to no op: book it apart.
    record_forward("(between ops)");
    let r = f();
    record_forward(name);
    r
}

fn mib(bytes: u64) -> f64 {
    bytes as f64 / (1024.0 * 1024.0)
}

impl fmt::Display for Profile {
    /// A table: op, forward calls / ms / allocations / MiB, backward likewise, share of the total.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{:<20} {:>6} {:>9} {:>7} {:>9} | {:>6} {:>9} {:>7} {:>9} | {:>6}",
            "op", "fwd n", "fwd ms", "allocs", "MiB", "bwd n", "bwd ms", "allocs", "MiB", "share"
        )?;
        for r in &self.ops {
            writeln!(
                f,
                "{:<20} {:>6} {:>9.2} {:>7} {:>9.1} | {:>6} {:>9.2} {:>7} {:>9.1} | {:>5.1}%",
                r.op,
                r.forward.calls,
                r.forward.seconds * 1e3,
                r.forward.alloc.allocations,
                mib(r.forward.alloc.bytes),
                r.backward.calls,
                r.backward.seconds * 1e3,
                r.backward.alloc.allocations,
                mib(r.backward.alloc.bytes),
                100.0 * r.seconds() / self.total_seconds.max(1e-12)
            )?;
        }
        write!(
            f,
            "total {:.1} ms, {} allocations, {:.1} MiB allocated",
            self.total_seconds * 1e3,
            self.total_alloc.allocations,
            mib(self.total_alloc.bytes)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Var;
    use fathom_tensor::Tensor;

    #[test]
    fn every_op_of_a_forward_and_backward_is_booked_once_per_call() {
        let w = Var::param(Tensor::<f64>::from_vec(vec![1.0, -2.0, 3.0], &[3]).unwrap());
        let x = Var::constant(Tensor::from_vec(vec![3.0, 4.0, 5.0], &[3]).unwrap());
        let (g, p) = profile(|| {
            let y = (&w * &x).relu();
            let loss = (&y + &y).sum_all();
            let g = loss.backward().unwrap();
            region("step", || {
                std::thread::sleep(std::time::Duration::from_millis(5))
            });
            g
        });
        assert_eq!(g.get(&w).unwrap().data(), &[6.0, 0.0, 10.0]);
        for (op, fwd, bwd) in [("mul", 1, 1), ("relu", 1, 1), ("add", 1, 1), ("sum", 1, 1)] {
            let r = p
                .get(op)
                .unwrap_or_else(|| panic!("{op} missing from\n{p}"));
            assert_eq!((r.forward.calls, r.backward.calls), (fwd, bwd), "{op}\n{p}");
        }
        // `y` is used twice, so its two gradients are summed once.
        assert_eq!(p.get("(grad accumulate)").unwrap().backward.calls, 1);
        let step = p.get("step").unwrap();
        assert_eq!(step.forward.calls, 1);
        assert!(step.forward.seconds >= 0.005, "{p}");
        assert!(p.total_seconds >= step.forward.seconds);
        assert!(!is_active());
    }

    #[test]
    fn nothing_is_recorded_outside_a_profile() {
        assert!(!is_active());
        let (_, outer) = profile(|| {
            let (_, inner) = profile(|| {
                let a = Var::param(Tensor::<f64>::ones(&[2]));
                a.relu()
            });
            assert_eq!(inner.get("relu").unwrap().forward.calls, 1);
        });
        assert!(outer.get("relu").is_none(), "{outer}");
    }
}
