//! Apprenticeship learning via inverse reinforcement learning (Abbeel & Ng, ICML
//! 2004): find a policy whose feature expectations `mu(pi) = E[sum_t gamma^t phi(s_t)]`
//! (Eq. 4) are within `epsilon` of the expert's `mu_E`, so that by Eq. 6-9 it does as
//! well as the expert, up to `epsilon`, on the unknown reward `R* = w* . phi` for any
//! `||w*||_2 <= 1`.
//!
//! # The algorithm (Sec. 3)
//! 1. Pick a random policy `pi^(0)` and compute `mu^(0)`.
//! 2. Compute `t^(i)` and `w^(i)`:
//!    - **max-margin** ([`Method::MaxMargin`], Eq. 10-12):
//!      `t^(i) = max_{||w||_2 <= 1} min_{j < i} w . (mu_E - mu^(j))`, a second-order
//!      cone program; by duality `t^(i)` is the distance from `mu_E` to the convex
//!      hull of `mu^(0..i)`;
//!    - **projection** ([`Method::Projection`], Sec. 3.1): `mu_bar^(i-1)` is the
//!      orthogonal projection of `mu_E` onto the line through `mu_bar^(i-2)` and
//!      `mu^(i-1)` (its coefficient clipped to `[0, 1]`, so onto the segment; with an
//!      optimal planner and an attainable `mu_E` the clip does not act),
//!      `w^(i) = mu_E - mu_bar^(i-1)`, `t^(i) = ||w^(i)||_2`.
//! 3. Stop if `t^(i) <= epsilon`.
//! 4. Plan the optimal policy `pi^(i)` for the reward `R = w^(i) . phi` (any
//!    [`solvers::Planner`]) and compute `mu^(i)`; go to 2.
//!
//! Both versions terminate within `O(k / ((1 - gamma)^2 epsilon^2) log(k / ((1 - gamma)
//! epsilon)))` iterations (Theorem 1; per iteration the distance shrinks by the
//! factor of Lemma 3, Eq. 16-17).
//!
//! The output (end of Sec. 3) is the mixture of the `pi^(i)` whose feature
//! expectations are the point of their convex hull closest to `mu_E`
//! ([`closest_point`], a QP), supported on at most `k + 1` policies by Caratheodory's
//! theorem ([`caratheodory`], footnote 6): [`Outcome::mixture`]. Alternatively
//! [`best_policy`] picks the single returned policy that is best for a given reward,
//! the "examine the policies" step; by Eq. 13 it is also within `epsilon`.
//!
//! [`mu_expert_exact`] and [`mu_expert_empirical`] (Eq. 5) give `mu_E`; [`mimic`],
//! [`parameterized_stochastic`] and [`parameterized_majority`] are the baselines of
//! Fig. 4 (Sec. 5.1).
//!
//! # Key design decision
//! [`Outcome::iterations`] is aligned with the policies: entry `i` holds `pi^(i)`,
//! `mu^(i)`, the `w^(i)` it was planned for (zeros for the random `pi^(0)`), and the
//! distance the method holds once `pi^(i)` is included, the paper's `t^(i+1)`. So
//! `iterations[i].t` is the `i`-th point of the paper's Fig. 3 curve, and a run that
//! converges after `n` planner calls has `n + 1` entries.
//!
//! # Numerics
//! *Scaling.* Feature expectations reach `1 / (1 - gamma)` (100 for `gamma = 0.99`).
//! Both conic problems are solved by Clarabel on translated and scaled data,
//! `d_j = (mu_j - mu_E) / c` with `c = max_j ||mu_j - mu_E||_inf`, so that every entry
//! is in `[-1, 1]`, and the answers are scaled back; Clarabel's tolerances (1e-8) then
//! hold relative to the problem's size. The closest-point QP is solved in its
//! second-order-cone form (minimise `r >= ||M lambda - mu_E||_2`), because with the
//! squared norm as objective an absolute gap of 1e-8 would pin the distance only to
//! 1e-4 near convergence; its weights are then polished on the optimal face, and
//! replaced by those of Wolfe's min-norm-point algorithm (an exact active-set method),
//! which meets the problem's optimality condition to round-off. The max-margin step's
//! `w` is made exact the same way where `mu_E` is outside the hull: the unit normal
//! from the closest point, whose margin is the step's `t` (the interior-point `w` is
//! good only to about the square root of the solver's tolerance, the margin being
//! flat to second order at the optimum).
//!
//! *Certificates.* The two problems are dual to each other, and any `w` with
//! `||w||_2 <= 1` and any simplex weights `lambda` bracket the common optimum:
//! `min_j w . (mu_E - mu_j) <= t* <= ||mu_E - M lambda||_2`. Each solve evaluates that
//! bracket from its own primal and dual variables. An answer is used only when
//! Clarabel reports `Solved`, or `AlmostSolved` (reduced accuracy, accepted on
//! purpose because near convergence the problems become degenerate), *and* the
//! bracket is narrower than [`CERTIFICATE_TOLERANCE`] (in units of `c`). Anything else
//! is an [`IrlError::Solver`], never a silently wrong `w` or mixture.
//!
//! # Example
//! ```
//! use irl::{Config, Method, apprenticeship, mu_expert_exact};
//! use mdp_core::{Features, TabularMdp, Transition, dot};
//! use solvers::{Planner, PolicyIteration};
//!
//! // A ring of 8 states: action 0 steps left, action 1 right, each with probability
//! // 0.8 (else the agent stays put). The features say which quarter of the ring the
//! // agent is in.
//! let n = 8;
//! let mut transitions = Vec::new();
//! for s in 0..n {
//!     for (action, next) in [(0, (s + n - 1) % n), (1, (s + 1) % n)] {
//!         transitions.push(Transition { state: s, action, next_state: next, probability: 0.8 });
//!         transitions.push(Transition { state: s, action, next_state: s, probability: 0.2 });
//!     }
//! }
//! let mdp = TabularMdp::new(n, 2, 0.9, vec![1.0 / n as f64; n], transitions)?;
//! let quarters: Vec<f64> = (0..n).flat_map(|s| (0..4).map(move |j| f64::from(u8::from(s / 2 == j)))).collect();
//! let phi = Features::state(n, 4, quarters)?;
//! let w_true = [0.1, -0.6, 0.3, 0.0]; // ||w*||_2 <= 1, unknown to the learner
//! let planner = PolicyIteration::default();
//!
//! // The expert is optimal for the true reward; mu_E is exact.
//! let expert = planner.plan(&mdp, &phi.reward(&w_true)?, None)?.policy;
//! let mu_expert = mu_expert_exact(&mdp, &phi, &expert)?;
//!
//! // gamma = 0.9, so values (and mu) reach 10: epsilon = 0.01 is 1e-3 of that.
//! let config = Config { method: Method::Projection, epsilon: 0.01, ..Config::default() };
//! let outcome = apprenticeship(&mdp, &phi, &mu_expert, &planner, &config)?;
//! assert!(outcome.converged());
//! assert!(outcome.iterations.windows(2).all(|p| p[1].t <= p[0].t));
//!
//! // The output mixture: at most k + 1 = 5 policies, within epsilon of mu_E, hence
//! // within epsilon of the expert's value for the true reward (Eq. 6-9).
//! let learned = outcome.mixture()?;
//! assert!(learned.distance <= 0.01);
//! assert!(learned.mixture.policies().len() <= 5);
//! assert!((dot(&w_true, &learned.point) - dot(&w_true, &mu_expert)).abs() <= 0.01);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod baselines;
mod error;
mod expert;
mod geometry;
mod learn;
#[cfg(test)]
mod test_support;

pub use baselines::{mimic, parameterized_majority, parameterized_stochastic};
pub use error::{IrlError, Result};
pub use expert::{EXPERT_TOLERANCE, mu_expert_empirical, mu_expert_exact};
pub use geometry::{CERTIFICATE_TOLERANCE, ClosestPoint, caratheodory, closest_point};
pub use learn::{
    Config, Iteration, LearnedMixture, Method, Outcome, Termination, apprenticeship, apprenticeship_observed,
    best_policy,
};

// Beyond the paper (issue #8): LPAL (the dual LP of Sec. 6), MWAL and MaxEnt IRL.
mod beyond;
mod lpal;
mod maxent;
mod mwal;

pub use beyond::{
    BeyondIteration, BeyondMethod, BeyondOutcome, GameValue, complement_expectations, game_margin,
    split_signed_weights, with_complements,
};
pub use lpal::{LpalConfig, LpalSolution, lpal, lpal_solution};
pub use maxent::{MaxEntConfig, SOFT_MAX_ITERATIONS, SoftPlan, maxent, soft_plan};
pub use mwal::{MWAL_MAX_ITERATIONS, MwalConfig, mwal, mwal_iterations, mwal_regret_bound};
