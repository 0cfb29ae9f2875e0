//! The expert's feature expectations `mu_E`: exactly from a policy (Eq. 4) or
//! estimated from demonstrations (Eq. 5).

use mdp_core::{Features, MuSolver, Policy, TabularMdp, Trajectory, empirical_feature_expectations};

use crate::error::{IrlError, Result};
use crate::learn::check_features;

/// The certified accuracy of [`mu_expert_exact`] on large MDPs: the visitation within
/// `EXPERT_TOLERANCE / (1 - gamma)` of the exact one in the 1-norm.
pub const EXPERT_TOLERANCE: f64 = 1e-12;

/// `mu_E = mu(pi_E)` exactly (Eq. 4), for an expert given as a policy.
///
/// On MDPs of fewer than 4096 states by one sparse LU; on larger ones by the multigrid
/// [`mdp_core::IterativeEvaluator`] (linear work and memory), every entry certified within
/// [`EXPERT_TOLERANCE`]` * max phi / (1 - gamma)` of the exact value.
pub fn mu_expert_exact(mdp: &TabularMdp, features: &Features, expert: &Policy) -> Result<Vec<f64>> {
    check_features(mdp, features)?;
    Ok(MuSolver::new(mdp, EXPERT_TOLERANCE)?.mu(features, expert)?)
}

/// The estimate `mu_hat_E = (1/m) sum_i sum_t gamma^t phi(s_t^(i))` of Eq. 5 from `m`
/// demonstrations of any lengths, each summed over the steps it has (footnote 4:
/// truncating at the epsilon-horizon changes `mu` by at most epsilon).
///
/// Errors if there is no trajectory, if a trajectory is empty, names a state or an
/// action outside `mdp`, or lacks the actions that state-action features need.
pub fn mu_expert_empirical(mdp: &TabularMdp, features: &Features, demonstrations: &[Trajectory]) -> Result<Vec<f64>> {
    check_features(mdp, features)?;
    if demonstrations.is_empty() {
        return Err(IrlError::Empty("set of demonstrations"));
    }
    for (i, trajectory) in demonstrations.iter().enumerate() {
        trajectory.validate(i, mdp.n_states(), mdp.n_actions())?;
    }
    Ok(empirical_feature_expectations(features, mdp.gamma(), demonstrations)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::two_states;
    use mdp_core::{MdpError, epsilon_horizon, feature_expectations, sample_trajectories};
    use rand::{SeedableRng, rngs::StdRng};

    fn traj(states: Vec<usize>) -> Trajectory {
        Trajectory { states, actions: None }
    }

    #[test]
    fn large_experts_are_evaluated_within_their_certificate() {
        // 4096 states: the multigrid path, against the sparse LU.
        use envs_gridworld::{Gridworld, GridworldConfig};
        let config = GridworldConfig { size: 64, macrocell: 8, ..GridworldConfig::default() };
        let world = Gridworld::new(&config, 2).unwrap();
        let (mdp, phi) = (world.mdp(), world.features());
        assert!(mdp.n_states() >= MuSolver::ITERATIVE_MIN_STATES);
        let reward = phi.reward(world.true_weights()).unwrap();
        let expert = solvers::optimal_plan(mdp, &reward).unwrap().policy;
        let mu = mu_expert_exact(mdp, phi, &expert).unwrap();
        let exact = feature_expectations(mdp, phi, &expert).unwrap();
        let bound = EXPERT_TOLERANCE / (1.0 - mdp.gamma());
        for (k, (a, b)) in mu.iter().zip(&exact).enumerate() {
            assert!((a - b).abs() <= bound + 1e-13, "feature {k}: {a} against the LU's {b}");
        }
    }

    #[test]
    fn exact_and_empirical_expert_feature_expectations() {
        let (mdp, phi) = two_states();
        // Always switch: 0, 1, 0, 1, ... so mu = (1, gamma) / (1 - gamma^2) (Eq. 4).
        let switch = Policy::deterministic(vec![1, 1], 2).unwrap();
        let mu = mu_expert_exact(&mdp, &phi, &switch).unwrap();
        assert!((mu[0] - 1.0 / 0.19).abs() < 1e-12 && (mu[1] - 0.9 / 0.19).abs() < 1e-12);
        // Eq. 5 over trajectories of different lengths: (1 + 0.81, 0.9) and (1, 0).
        let mu = mu_expert_empirical(&mdp, &phi, &[traj(vec![0, 1, 0]), traj(vec![0])]).unwrap();
        assert!((mu[0] - (1.81 + 1.0) / 2.0).abs() < 1e-12 && (mu[1] - 0.45).abs() < 1e-12);
    }

    #[test]
    fn monte_carlo_estimate_is_within_the_hoeffding_interval() {
        // Theorem 2's Eq. 18: (1 - gamma) |mu_i - mu_hat_i| <= tau with probability
        // >= 1 - 2 exp(-2 tau^2 m) per component; plus the truncation of footnote 4.
        let (mdp, phi) = two_states();
        let uniform = Policy::uniform(2, 2).unwrap();
        let exact = mu_expert_exact(&mdp, &phi, &uniform).unwrap();
        let (m, truncation, delta): (usize, f64, f64) = (2000, 1e-3, 1e-9);
        let horizon = epsilon_horizon(mdp.gamma(), truncation).unwrap();
        let demos = sample_trajectories(&mdp, &uniform, m, horizon, &mut StdRng::seed_from_u64(4));
        let estimate = mu_expert_empirical(&mdp, &phi, &demos).unwrap();
        let tau = ((2.0 * 2.0 / delta).ln() / (2.0 * m as f64)).sqrt();
        for (e, x) in estimate.iter().zip(&exact) {
            assert!((e - x).abs() <= tau / (1.0 - mdp.gamma()) + truncation, "{estimate:?} vs {exact:?}");
        }
    }

    #[test]
    fn bad_demonstrations_are_errors() {
        let (mdp, phi) = two_states();
        assert!(matches!(mu_expert_empirical(&mdp, &phi, &[]), Err(IrlError::Empty(_))));
        let err = mu_expert_empirical(&mdp, &phi, &[traj(vec![0]), traj(vec![0, 5])]).unwrap_err();
        assert!(matches!(err, IrlError::Mdp(MdpError::StateIndex { state: 5, .. })), "{err:?}");
        let err = mu_expert_empirical(&mdp, &phi, &[traj(vec![])]).unwrap_err();
        assert!(matches!(err, IrlError::Mdp(MdpError::EmptyTrajectory(0))), "{err:?}");
        let bad_action = Trajectory { states: vec![0, 1], actions: Some(vec![0, 2]) };
        assert!(matches!(
            mu_expert_empirical(&mdp, &phi, &[bad_action]),
            Err(IrlError::Mdp(MdpError::ActionIndex { .. }))
        ));
        let three = Features::from_rows(&[vec![1.0], vec![0.0], vec![0.5]]).unwrap();
        assert!(matches!(mu_expert_empirical(&mdp, &three, &[traj(vec![0])]), Err(IrlError::Length { .. })));
        let policy = Policy::deterministic(vec![0, 0, 0], 2).unwrap();
        assert!(matches!(mu_expert_exact(&mdp, &phi, &policy), Err(IrlError::Mdp(MdpError::Mismatch { .. }))));
    }
}
