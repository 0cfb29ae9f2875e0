//! Trajectories, their sampling with a seeded RNG, the epsilon-horizon of footnote 4
//! and the empirical feature expectations of Eq. 5.

use rand::Rng;

use crate::{FeatureKind, Features, MdpError, Mixture, Policy, Result, TabularMdp};

/// One trajectory `s_0, s_1, ...`, with the actions taken if they were observed.
///
/// When present, `actions[t]` is the action taken in `states[t]`, so both have the
/// same length.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Trajectory {
    /// Visited states.
    pub states: Vec<usize>,
    /// Actions taken, when known.
    pub actions: Option<Vec<usize>>,
}

impl Trajectory {
    /// Checks indices against an MDP's sizes; `index` names the trajectory in errors.
    pub fn validate(&self, index: usize, n_states: usize, n_actions: usize) -> Result<()> {
        if self.states.is_empty() {
            return Err(MdpError::EmptyTrajectory(index));
        }
        if let Some(t) = self.states.iter().position(|&s| s >= n_states) {
            return Err(MdpError::StateIndex {
                what: format!("trajectory {index}, step {t}"),
                state: self.states[t],
                n_states,
            });
        }
        if let Some(actions) = &self.actions {
            if actions.len() != self.states.len() {
                return Err(MdpError::ActionCount {
                    trajectory: index,
                    actions: actions.len(),
                    states: self.states.len(),
                });
            }
            if let Some(t) = actions.iter().position(|&a| a >= n_actions) {
                return Err(MdpError::ActionIndex {
                    what: format!("trajectory {index}, step {t}"),
                    action: actions[t],
                    n_actions,
                });
            }
        }
        Ok(())
    }
}

/// The epsilon-horizon `H = ceil(log_gamma(epsilon (1 - gamma)))` of footnote 4:
/// truncating `sum_t gamma^t phi(s_t)` after `H` steps changes each component of
/// `(1 - gamma) mu` by at most `epsilon (1 - gamma)`, i.e. `mu` by at most `epsilon`.
///
/// Needs `gamma` in `[0, 1)` and `epsilon > 0`; returns at least 1.
pub fn epsilon_horizon(gamma: f64, epsilon: f64) -> Result<usize> {
    if !(0.0..1.0).contains(&gamma) {
        return Err(MdpError::Discount(gamma));
    }
    if !(epsilon > 0.0 && epsilon.is_finite()) {
        return Err(MdpError::Parameter { name: "epsilon", value: epsilon, why: "expected a finite positive number" });
    }
    if gamma == 0.0 {
        return Ok(1);
    }
    let h = (epsilon * (1.0 - gamma)).ln() / gamma.ln();
    Ok((h.ceil().max(1.0)) as usize)
}

/// Samples one trajectory of `horizon` steps: `s_0 ~ D`, `a_t ~ pi(. | s_t)`,
/// `s_{t+1} ~ P(. | s_t, a_t)`.
///
/// # Panics
/// If `horizon` is 0 (a trajectory has at least one state: [`Trajectory::validate`]
/// and [`empirical_feature_expectations`] refuse an empty one), or if `policy` and
/// `mdp` disagree on the number of states or of actions.
pub fn sample_trajectory<R: Rng + ?Sized>(
    mdp: &TabularMdp,
    policy: &Policy,
    horizon: usize,
    rng: &mut R,
) -> Trajectory {
    assert_eq!(policy.n_states(), mdp.n_states(), "policy and mdp disagree on the number of states");
    assert_eq!(policy.n_actions(), mdp.n_actions(), "policy and mdp disagree on the number of actions");
    let mut states = Vec::with_capacity(horizon);
    assert!(horizon > 0, "sample_trajectory: the horizon must be at least 1 step");
    let mut actions = Vec::with_capacity(horizon);
    let mut s = mdp.sample_initial(rng);
    for t in 0..horizon {
        let a = policy.sample_action(s, rng);
        states.push(s);
        actions.push(a);
        if t + 1 < horizon {
            s = mdp.sample_next(s, a, rng);
        }
    }
    Trajectory { states, actions: Some(actions) }
}

/// Samples `count` trajectories of `horizon` steps from one RNG, in order.
///
/// # Panics
/// As [`sample_trajectory`] (with `count > 0`).
pub fn sample_trajectories<R: Rng + ?Sized>(
    mdp: &TabularMdp,
    policy: &Policy,
    count: usize,
    horizon: usize,
    rng: &mut R,
) -> Vec<Trajectory> {
    (0..count).map(|_| sample_trajectory(mdp, policy, horizon, rng)).collect()
}

impl Mixture {
    /// Samples a trajectory of the mixture: the component is drawn once, at the start,
    /// and followed for the whole trajectory (Sec. 2). Returns the component index too.
    ///
    /// # Panics
    /// As [`sample_trajectory`].
    pub fn sample_trajectory<R: Rng + ?Sized>(
        &self,
        mdp: &TabularMdp,
        horizon: usize,
        rng: &mut R,
    ) -> (usize, Trajectory) {
        let i = self.sample_component(rng);
        (i, sample_trajectory(mdp, &self.policies()[i], horizon, rng))
    }
}

/// The empirical feature expectations of Eq. 5,
/// `mu_hat = (1/m) sum_i sum_t gamma^t phi(s_t^(i))`, over trajectories of any length
/// (each truncated where it ends). State-action features need the actions.
pub fn empirical_feature_expectations(
    features: &Features,
    gamma: f64,
    trajectories: &[Trajectory],
) -> Result<Vec<f64>> {
    if !(0.0..1.0).contains(&gamma) {
        return Err(MdpError::Discount(gamma));
    }
    if trajectories.is_empty() {
        return Err(MdpError::NoData("trajectory set"));
    }
    let n_actions = match features.kind() {
        FeatureKind::State => usize::MAX,
        FeatureKind::StateAction { n_actions } => n_actions,
    };
    let mut mu = vec![0.0; features.n_features()];
    for (i, trajectory) in trajectories.iter().enumerate() {
        trajectory.validate(i, features.n_states(), n_actions)?;
        let actions = match (features.kind(), &trajectory.actions) {
            (FeatureKind::StateAction { .. }, None) => return Err(MdpError::MissingActions(i)),
            (_, actions) => actions.as_deref(),
        };
        let mut discount = 1.0;
        for (t, &s) in trajectory.states.iter().enumerate() {
            let a = actions.map_or(0, |a| a[t]);
            features.row(s, a).add_scaled_to(&mut mu, discount);
            discount *= gamma;
        }
    }
    let m = trajectories.len() as f64;
    mu.iter_mut().for_each(|x| *x /= m);
    Ok(mu)
}
