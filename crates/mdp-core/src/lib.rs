//! The vocabulary of apprenticeship learning (Abbeel & Ng, ICML 2004, Sec. 2).
//!
//! - [`TabularMdp`]: a finite MDP\R `(S, A, T, gamma, D)`, validated once when built.
//! - [`Features`]: `phi: S -> [0, 1]^k` (or `S x A -> [0, 1]^k`, footnote 3), and the
//!   linear [`Reward`] `R = w . phi`.
//! - [`Policy`] (deterministic or stochastic) and the [`Mixture`] of Sec. 2, whose
//!   component is chosen once per trajectory.
//! - [`sample_trajectory`] with a caller's RNG, the [`epsilon_horizon`] of footnote 4.
//! - Feature expectations `mu(pi) = E[sum_t gamma^t phi(s_t) | pi]` (Eq. 4), exactly by
//!   [`feature_expectations`], and empirically from trajectories by
//!   [`empirical_feature_expectations`] (Eq. 5).
//!
//! # Exact evaluation
//! The discounted state visitation `d = sum_t gamma^t (P_pi^T)^t D` solves
//! `(I - gamma P_pi^T) d = D`, and `mu(pi) = sum_s d(s) sum_a pi(a|s) phi(s, a)`. The
//! values solve the transposed system `(I - gamma P_pi) V = r_pi`. [`Evaluator`] builds
//! the sparsity pattern and the symbolic LU of that matrix once per MDP (it does not
//! depend on the policy) and refactorises numerically per policy.
//!
//! [`feature_expectations`], [`discounted_visitation`], [`policy_values`] and
//! [`Mixture::feature_expectations`] always take that sparse LU, whatever the size:
//! fine for thousands of states, but its cost grows faster than the MDP (about
//! `S^1.5` on the gridworlds; at 256 x 256 it took 285 ms against 37.6 ms for the
//! iterative solve, benches in docs/performance.md). For
//! large MDPs use [`IterativeEvaluator`] (restarted GMRES with an aggregation
//! multigrid, linear work and memory, each answer certified by its residual:
//! `set_policy`, then `visitation(tol, warm)` or `values_for(reward_pi, tol, warm)`),
//! as `irl::mu_expert_exact` and the IRL loop do from 4096 states. [`MuSolver`] picks
//! between the two by that size and computes `mu` for one policy after another.
//!
//! # Memory of feature maps
//! [`Features`] stores `phi` densely (`8 k` bytes per state, or per `(state, action)`)
//! or sparsely as compressed sparse rows ([`Features::sparse_state`]: a `u32` index and
//! an `f64` value per non-zero, plus an 8-byte row start, `12 nnz + 8` bytes per row).
//! One-hot features such as the gridworld's macrocells need the sparse form at scale:
//! a 1024 x 1024 grid with 4096 macrocell features takes 20 MB sparse, 34 GB dense.
//! Consumers read rows through [`FeatureRow`] (non-zeros by increasing index, `dot`,
//! `add_scaled_to`), so both storages give the same numbers; the rewards and feature
//! expectations cost `O(nnz)` when sparse.
//!
//! # Example
//! ```
//! use mdp_core::{feature_expectations, Features, Policy, TabularMdp, Transition};
//!
//! // Two states; action 0 stays, action 1 switches. Start in state 0.
//! let t = |state, action, next_state| Transition { state, action, next_state, probability: 1.0 };
//! let mdp = TabularMdp::new(2, 2, 0.9, vec![1.0, 0.0],
//!     [t(0, 0, 0), t(0, 1, 1), t(1, 0, 1), t(1, 1, 0)])?;
//! let phi = Features::from_rows(&[vec![1.0, 0.0], vec![0.0, 1.0]])?;
//!
//! // Always switch: states 0, 1, 0, 1, ... so mu = (1, gamma) / (1 - gamma^2).
//! let switch = Policy::deterministic(vec![1, 1], 2)?;
//! let mu = feature_expectations(&mdp, &phi, &switch)?;
//! assert!((mu[0] - 1.0 / (1.0 - 0.81)).abs() < 1e-12);
//! assert!((mu[1] - 0.9 / (1.0 - 0.81)).abs() < 1e-12);
//! # Ok::<(), mdp_core::MdpError>(())
//! ```

mod error;
mod evaluation;
mod features;
mod mdp;
mod multilevel;
mod policy;
mod rollout;
#[cfg(feature = "testing")]
pub mod testing;

pub use error::{MdpError, Result, shown};
pub use evaluation::{
    Certified, Evaluator, ITERATIVE_MAX_ITERATIONS, IterativeEvaluator, MuSolver, PolicySystem, discounted_visitation,
    feature_expectations, features_from_visitation, objective, policy_reward, policy_values,
};
pub use features::{FeatureKind, FeatureRow, Features, Reward, dot};
pub use mdp::{SUM_TOLERANCE, SuccessorBlock, TabularMdp, Transition};
pub use policy::{Mixture, Policy};
/// The `rand` whose [`rand::Rng`] the sampling functions take (0.10), so that a caller
/// need not match its version: `mdp_core::rand::rngs::StdRng`.
pub use rand;
pub use rollout::{
    Trajectory, empirical_feature_expectations, epsilon_horizon, sample_trajectories, sample_trajectory,
};

/// Runs `f` on rayon's pool with a helper task that keeps the pool's other workers
/// awake, calling `rayon::yield_now` until `f` returns, so that the two-half joins of
/// the sweeps (tasks of tens of microseconds) are stolen at once instead of waking a
/// sleeping worker each time. The numbers do not depend on it: the halves are fixed by
/// the size. Call it from outside the pool only. If `f` panics, the helper stops too
/// and the panic goes on to the caller (the scope waits for its tasks first).
#[doc(hidden)]
pub fn on_pool_with_helper<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    use std::sync::atomic::{AtomicBool, Ordering};
    /// Tells the helper to stop when dropped, on return or on unwinding.
    struct StopOnDrop<'a>(&'a AtomicBool);
    impl Drop for StopOnDrop<'_> {
        fn drop(&mut self) {
            self.0.store(true, Ordering::Release);
        }
    }
    let stop = AtomicBool::new(false);
    rayon::scope(|s| {
        s.spawn(|_| {
            while !stop.load(Ordering::Acquire) {
                if rayon::yield_now() != Some(rayon::Yield::Executed) {
                    std::hint::spin_loop();
                }
            }
        });
        let _stop = StopOnDrop(&stop);
        f()
    })
}

#[cfg(test)]
mod tests {
    /// The helper stops when the work returns and when it panics: a panic reaches the
    /// caller instead of leaving the scope waiting on the spinning task forever.
    #[test]
    fn the_helper_stops_on_return_and_on_panic() {
        assert_eq!(crate::on_pool_with_helper(|| rayon::join(|| 1, || 2)), (1, 2));
        let caught = std::panic::catch_unwind(|| crate::on_pool_with_helper(|| panic!("inside the solve")));
        let message = caught.expect_err("the panic should reach the caller");
        assert_eq!(message.downcast_ref::<&str>(), Some(&"inside the solve"));
    }
}
