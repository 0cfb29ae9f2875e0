//! MWAL: the multiplicative-weights apprenticeship learner of Syed & Schapire, *A
//! game-theoretic approach to apprenticeship learning* (NIPS 2007).
//!
//! # The algorithm
//! With `k` features, `T` iterations, `beta = (1 + sqrt(2 ln k / T))^-1` and `W = 1`:
//! for `t = 1..=T`, plan `pi^(t)` for the reward `w^(t) . phi` with `w^(t) = W / sum W`
//! (any [`Planner`]), compute `mu^(t) = mu(pi^(t))` exactly (Eq. 4), and update
//! `W_i <- W_i beta^G(i, mu^(t))` with `G(i, mu) = ((1 - gamma) (mu_i - mu_E,i) + 2) / 4`.
//! The output is the uniform mixture of `pi^(1..=T)`. The paper's `T` for a guarantee
//! of `epsilon` is `ceil(9 ln k / (2 ((1 - gamma) epsilon)^2))` ([`mwal_iterations`]),
//! about `2e7` for `k = 64`, `gamma = 0.99`, `epsilon = 0.1`: cap it with
//! [`MwalConfig::iterations`].
//!
//! # What it guarantees
//! The `w`-player's multiplicative weights have regret at most
//! `Delta_T = sqrt(2 ln k / T) + ln k / T` per round on losses in `[0, 1]` (Freund &
//! Schapire 1999, Cor. 4, with this `beta`), and the planner best-responds, so the
//! mixture's margin (see [`game_margin`](crate::game_margin)) is within
//! `4 Delta_T + (1 - gamma) mean_t suboptimality_t` of the game value `v*`
//! ([`mwal_regret_bound`] gives `4 Delta_T`). Independently of that a-priori bound, the
//! run certifies a bracket a posteriori: the margin of the mixture is attained, so at
//! most `v*`; and each `w^(t)` bounds `v* <= (1 - gamma) (w^(t) . (mu^(t) - mu_E) +
//! suboptimality_t)`, the planner's certified suboptimality making up for its inexact
//! best response. [`BeyondOutcome::converged`] says whether that bracket is narrower
//! than `(1 - gamma) epsilon`, in which case the mixture is within `epsilon` of the
//! best guarantee `V(pi_E) + v* / (1 - gamma)` on every reward in the simplex.
//!
//! The planner is warm-started from the previous iteration's values: consecutive
//! rewards differ by one multiplicative step, so those values are close.

use mdp_core::{Features, MuSolver, TabularMdp};
use solvers::Planner;

use crate::beyond::{
    BeyondIteration, BeyondMethod, BeyondOutcome, GameValue, PolicySet, advantage, check_inputs, distance, game_margin,
    normalized,
};
use crate::error::{IrlError, Result};

/// The parameters of [`mwal`].
#[derive(Debug, Clone, PartialEq)]
pub struct MwalConfig {
    /// The accuracy `epsilon` (unscaled value units, like [`Config::epsilon`](crate::Config::epsilon))
    /// that sets the paper's `T` and the test of [`BeyondOutcome::converged`].
    pub epsilon: f64,
    /// `T`; `None` for the paper's [`mwal_iterations`].
    pub iterations: Option<usize>,
}

impl Default for MwalConfig {
    /// `epsilon = 0.1` and the paper's `T`.
    fn default() -> Self {
        Self { epsilon: 0.1, iterations: None }
    }
}

impl MwalConfig {
    /// Checks that `epsilon` is finite and positive and `T` at least 1.
    pub fn validate(&self) -> Result<()> {
        if !(self.epsilon.is_finite() && self.epsilon > 0.0) {
            return Err(IrlError::Config {
                name: "epsilon",
                value: self.epsilon,
                why: "expected a finite positive number",
            });
        }
        if self.iterations == Some(0) {
            return Err(IrlError::Config { name: "iterations", value: 0.0, why: "expected at least 1" });
        }
        Ok(())
    }
}

/// The most iterations [`mwal`] runs (each one a planner call and a history entry of
/// `2k` numbers). The paper's `T` for the 64 features of Sec. 5.1 at `gamma = 0.99`,
/// `epsilon = 0.1` is about `1.9e7`, beyond it: such a run is an error that asks for an
/// explicit [`MwalConfig::iterations`].
pub const MWAL_MAX_ITERATIONS: usize = 1_000_000;

/// The paper's `T = ceil(9 ln k / (2 ((1 - gamma) epsilon)^2))`, at least 1. Where it
/// is not a finite number (`gamma = 1`, a tiny or NaN `epsilon`), `usize::MAX`: more
/// than [`MWAL_MAX_ITERATIONS`], so that [`mwal`] refuses to run it.
pub fn mwal_iterations(n_features: usize, gamma: f64, epsilon: f64) -> usize {
    let scaled = (1.0 - gamma) * epsilon;
    let t = (9.0 * (n_features as f64).ln() / (2.0 * scaled * scaled)).ceil();
    // An epsilon so small that `t` overflows to infinity saturates at `usize::MAX` (the
    // cast saturates), rather than falling back to one iteration; NaN (which the cast
    // would make 0) goes there too.
    if t.is_nan() {
        usize::MAX
    } else if t >= 1.0 {
        t as usize
    } else {
        1
    }
}

/// `4 Delta_T = 4 (sqrt(2 ln k / T) + ln k / T)`: how far below the game value the
/// margin of MWAL's mixture can be after `T` iterations with an exact planner.
pub fn mwal_regret_bound(n_features: usize, iterations: usize) -> f64 {
    let (ln_k, t) = ((n_features as f64).ln(), iterations as f64);
    4.0 * ((2.0 * ln_k / t).sqrt() + ln_k / t)
}

/// MWAL (see the module documentation): the uniform mixture of `T` best responses to
/// multiplicative-weights rewards.
///
/// The outcome holds the distinct policies with their share of the `T` iterations as
/// mixture weights, their exact `mu`, the average `w^(t)` as `w`, one history entry
/// per iteration and the certified bracket on the game value. Assumes `w*` in the
/// simplex; for signed weights see [`with_complements`](crate::with_complements).
///
/// Errors if the inputs do not fit, the planner fails, or `T` exceeds
/// [`MWAL_MAX_ITERATIONS`].
pub fn mwal(
    mdp: &TabularMdp,
    features: &Features,
    mu_expert: &[f64],
    planner: &dyn Planner,
    config: &MwalConfig,
) -> Result<BeyondOutcome> {
    config.validate()?;
    let k = check_inputs(mdp, features, mu_expert)?;
    let gamma = mdp.gamma();
    let scale = 1.0 - gamma;
    let t_max = config.iterations.unwrap_or_else(|| mwal_iterations(k, gamma, config.epsilon));
    if t_max > MWAL_MAX_ITERATIONS {
        return Err(IrlError::Config {
            name: "iterations",
            value: t_max as f64,
            why: match config.iterations {
                Some(_) => "more than MWAL_MAX_ITERATIONS (1000000) rounds",
                None => {
                    "the paper's T for this epsilon is more than MWAL_MAX_ITERATIONS (1000000): set MwalConfig::iterations"
                }
            },
        });
    }
    let beta = 1.0 / (1.0 + (2.0 * (k as f64).ln() / t_max as f64).sqrt());

    let mut mu_solver = MuSolver::exact(mdp)?;
    let mut set = PolicySet::default();
    let mut weights = vec![1.0; k];
    let mut w_sum = vec![0.0; k];
    let mut mu_sum = vec![0.0; k];
    let mut upper = f64::INFINITY;
    let mut warm: Option<Vec<f64>> = None;
    let mut history = Vec::with_capacity(t_max);
    for t in 1..=t_max {
        let w = normalized(&weights);
        let plan = planner.plan(mdp, &features.reward(&w)?, warm.as_deref())?;
        let j = set.add(plan.policy, |p| Ok(mu_solver.mu(features, p)?))?;
        let mu = &set.mus[j];
        upper = upper.min(scale * (advantage(&w, mu, mu_expert) + plan.suboptimality));
        for ((wi, &m), &e) in weights.iter_mut().zip(mu).zip(mu_expert) {
            *wi *= beta.powf((scale * (m - e) + 2.0) / 4.0);
        }
        // Rescale so the largest weight is 1: only the ratios matter.
        let max = weights.iter().copied().fold(0.0, f64::max);
        weights.iter_mut().for_each(|x| *x /= max);
        w_sum.iter_mut().zip(&w).for_each(|(s, x)| *s += x);
        mu_sum.iter_mut().zip(mu).for_each(|(s, m)| *s += m);
        let average: Vec<f64> = mu_sum.iter().map(|s| s / t as f64).collect();
        history.push(BeyondIteration { t: distance(mu_expert, &average), w, mu: mu.clone(), policy: Some(j) });
        warm = Some(plan.values);
    }
    let mixture_weights: Vec<f64> = set.counts.iter().map(|&c| c as f64 / t_max as f64).collect();
    let outcome = BeyondOutcome {
        method: BeyondMethod::Mwal,
        mu_expert: mu_expert.to_vec(),
        policies: set.policies,
        mus: set.mus,
        weights: mixture_weights,
        w: w_sum.iter().map(|s| s / t_max as f64).collect(),
        history,
        iterations: t_max,
        converged: false,
        game_value: None,
    };
    let lower = game_margin(&outcome.point(), mu_expert, gamma);
    Ok(BeyondOutcome {
        converged: upper - lower <= scale * config.epsilon,
        game_value: Some(GameValue { lower, upper }),
        ..outcome
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_iteration_count_and_bound() {
        // 9 ln 64 / (2 (0.01 * 0.1)^2) = 1.87e7.
        assert_eq!(mwal_iterations(64, 0.99, 0.1), (9.0 * 64f64.ln() / 2e-6).ceil() as usize);
        assert_eq!(mwal_iterations(1, 0.9, 0.1), 1);
        // The square of a tiny epsilon underflows: the count saturates, not 1 (which ran
        // one iteration where 1e-2 is refused as too many).
        assert_eq!(mwal_iterations(2, 0.9, 1e-200), usize::MAX);
        assert_eq!(mwal_iterations(2, 0.9, 1e-150), usize::MAX);
        assert_eq!(mwal_iterations(2, 0.9, 1e6), 1);
        assert_eq!(mwal_iterations(64, 0.99, f64::NAN), usize::MAX);
        assert_eq!(mwal_iterations(64, f64::NAN, 0.1), usize::MAX);
        // k = 4, T = 200: 4 (sqrt(2 ln 4 / 200) + ln 4 / 200).
        let expected = 4.0 * ((2.0 * 4f64.ln() / 200.0).sqrt() + 4f64.ln() / 200.0);
        assert!((mwal_regret_bound(4, 200) - expected).abs() < 1e-15);
        assert!(MwalConfig { iterations: Some(0), ..MwalConfig::default() }.validate().is_err());
        assert!(MwalConfig { epsilon: 0.0, ..MwalConfig::default() }.validate().is_err());
        assert!(mwal_iterations(64, 0.99, 0.1) > MWAL_MAX_ITERATIONS);
    }

    #[test]
    fn too_many_rounds_are_refused_with_the_limit() {
        let (mdp, features) = crate::test_support::two_states();
        let mu = vec![1.0; features.n_features()];
        let planner = solvers::ValueIteration::default();
        let limit = MWAL_MAX_ITERATIONS.to_string();
        for (iterations, says) in [(Some(MWAL_MAX_ITERATIONS + 1), "rounds"), (None, "set MwalConfig::iterations")] {
            let config = MwalConfig { epsilon: 1e-3, iterations };
            let error = mwal(&mdp, &features, &mu, &planner, &config).unwrap_err().to_string();
            assert!(error.contains(&limit) && error.contains(says), "{error}");
        }
    }
}
