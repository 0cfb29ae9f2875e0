//! The methods beyond the paper (LPAL, MWAL, MaxEnt IRL) on random MDPs and small
//! gridworlds, each checked against an oracle that does not share its code path:
//! exact feature expectations from `mdp_core`, optimal values from policy iteration
//! (the dual side of LPAL's LP), the multiplicative-weights regret bound, and the
//! soft Bellman equation recomputed here from the transition probabilities.

mod common;

use envs_gridworld::{Gridworld, GridworldConfig};
use irl::{
    BeyondOutcome, IrlError, LpalConfig, MaxEntConfig, MwalConfig, complement_expectations, game_margin, lpal,
    lpal_solution, maxent, mu_expert_exact, mwal, mwal_regret_bound, soft_plan, split_signed_weights, with_complements,
};
use mdp_core::{Features, Mixture, Policy, TabularMdp, dot, feature_expectations};
use rand::{RngExt, SeedableRng, rngs::StdRng};
use solvers::{Planner, PolicyIteration};

/// LPAL's certificate tolerance (scaled values lie in [-1, 1]).
const LP_TOL: f64 = 1e-6;
/// Round-off in recomputed values.
const ROUND_OFF: f64 = 1e-9;

fn random_mdp(seed: u64, n: usize, a: usize, k: usize, gamma: f64) -> (TabularMdp, Features) {
    common::random_mdp(&mut StdRng::seed_from_u64(seed), n, a, k, gamma)
}

/// Weights in the simplex (what LPAL and MWAL assume).
fn simplex_weights(rng: &mut StdRng, k: usize) -> Vec<f64> {
    let w: Vec<f64> = (0..k).map(|_| rng.random::<f64>()).collect();
    let total: f64 = w.iter().sum();
    w.iter().map(|x| x / total).collect()
}

/// A random stochastic policy of full support.
fn random_stochastic(rng: &mut StdRng, n: usize, a: usize) -> Policy {
    let mut table = Vec::with_capacity(n * a);
    for _ in 0..n {
        let row: Vec<f64> = (0..a).map(|_| rng.random::<f64>() + 0.1).collect();
        let total: f64 = row.iter().sum();
        table.extend(row.iter().map(|x| x / total));
    }
    Policy::stochastic(table, a).unwrap()
}

fn optimal(mdp: &TabularMdp, features: &Features, w: &[f64]) -> Policy {
    PolicyIteration::default().plan(mdp, &features.reward(w).unwrap(), None).unwrap().policy
}

fn gridworld(size: usize, macrocell: usize, seed: u64) -> Gridworld {
    Gridworld::new(&GridworldConfig { size, macrocell, ..Default::default() }, seed).unwrap()
}

/// The game value `min_w max_pi (1 - gamma) w . (mu(pi) - mu_E)` at one `w`, from an
/// optimal policy: an upper bound on the game value (weak duality).
fn best_response_value(mdp: &TabularMdp, features: &Features, mu_expert: &[f64], w: &[f64]) -> f64 {
    let mu = feature_expectations(mdp, features, &optimal(mdp, features, w)).unwrap();
    (1.0 - mdp.gamma()) * (dot(w, &mu) - dot(w, mu_expert))
}

/// Everything an LPAL solution promises, against independent oracles; returns `B`.
#[track_caller]
fn check_lpal(mdp: &TabularMdp, features: &Features, mu_expert: &[f64]) -> f64 {
    let solution = lpal_solution(mdp, features, mu_expert, &LpalConfig::default()).unwrap();
    let (n, a, gamma) = (mdp.n_states(), mdp.n_actions(), mdp.gamma());
    let x = &solution.visitation;
    assert_eq!(x.len(), n * a);
    assert!(x.iter().all(|&v| v >= 0.0));
    // Bellman flow: sum_a x(s, a) - gamma sum_{s', a'} P(s | s', a') x(s', a') = D(s).
    let mut inflow = vec![0.0; n];
    for s in 0..n {
        let block = mdp.block(s);
        for action in 0..a {
            for (&next, &p) in block.successors.iter().zip(block.row(action)) {
                inflow[next as usize] += gamma * p * x[s * a + action];
            }
        }
    }
    let scale = 1.0 / (1.0 - gamma);
    for s in 0..n {
        let out: f64 = x[s * a..(s + 1) * a].iter().sum();
        let residual = out - inflow[s] - mdp.initial()[s];
        assert!(residual.abs() <= 1e-7 * scale, "flow at state {s}: residual {residual:e}");
    }
    // The policy pi = x / sum_a x attains B exactly (mu from mdp_core, not the LP).
    let outcome = &solution.outcome;
    assert_eq!(outcome.policies.len(), 1);
    let mu = feature_expectations(mdp, features, &outcome.policies[0]).unwrap();
    let b = solution.game_value;
    let attained = game_margin(&mu, mu_expert, gamma);
    assert!((attained - b).abs() <= LP_TOL, "policy margin {attained} vs B = {b}");
    for (m, o) in mu.iter().zip(&outcome.mus[0]) {
        assert!((m - o).abs() <= ROUND_OFF * scale);
    }
    // B is the optimum: the best response to LPAL's dual w (policy iteration) does no
    // better than B, so no policy's margin exceeds B (weak duality closes the gap).
    let w = &outcome.w;
    assert!(w.iter().all(|&x| x >= 0.0) && (w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    let upper = best_response_value(mdp, features, mu_expert, w);
    assert!(upper >= b - LP_TOL && upper <= b + LP_TOL, "dual bound {upper} vs B = {b}");
    let gv = outcome.game_value.unwrap();
    assert!(gv.lower <= b + LP_TOL && gv.upper >= b - LP_TOL && gv.upper - gv.lower <= LP_TOL, "{gv:?}");
    // And no deterministic policy beats it (a few random ones, and the simplex vertices' optima).
    let mut rng = StdRng::seed_from_u64(n as u64);
    for _ in 0..5 {
        let p = Policy::deterministic((0..n).map(|_| rng.random_range(0..a)).collect(), a).unwrap();
        let m = game_margin(&feature_expectations(mdp, features, &p).unwrap(), mu_expert, gamma);
        assert!(m <= b + LP_TOL, "a random policy has margin {m} > B = {b}");
    }
    b
}

#[test]
fn lpal_visitation_is_a_flow_and_its_value_is_the_lp_optimum() {
    for seed in 0..4 {
        let (mdp, phi) = random_mdp(seed, 15, 3, 3, 0.9);
        let mut rng = StdRng::seed_from_u64(100 + seed);
        // An expert optimal for a simplex w*: mu_E attainable, so B >= 0, and LPAL's
        // policy is at least as good as the expert on w* (the game's guarantee).
        let w_star = simplex_weights(&mut rng, 3);
        let mu_e = mu_expert_exact(&mdp, &phi, &optimal(&mdp, &phi, &w_star)).unwrap();
        let b = check_lpal(&mdp, &phi, &mu_e);
        assert!(b >= -LP_TOL, "seed {seed}: B = {b}");
        let outcome = lpal(&mdp, &phi, &mu_e, &LpalConfig::default()).unwrap();
        let gain = (1.0 - mdp.gamma()) * (dot(&w_star, &outcome.mus[0]) - dot(&w_star, &mu_e));
        assert!(gain >= b - LP_TOL, "seed {seed}: gain {gain} below B = {b}");
        // A mu_E no policy reaches (every feature at its maximum): B < 0, still certified.
        let high = vec![1.0 / (1.0 - mdp.gamma()); 3];
        assert!(check_lpal(&mdp, &phi, &high) < 0.0);
    }
    // A gridworld of Sec. 5.1 (16 macrocells, w* in the simplex by footnote 7).
    let world = gridworld(16, 4, 5);
    let (mdp, phi) = (world.mdp(), world.features());
    let mu_e = mu_expert_exact(mdp, phi, &optimal(mdp, phi, world.true_weights())).unwrap();
    let b = check_lpal(mdp, phi, &mu_e);
    assert!(b >= -LP_TOL);
}

/// The mixture's margin and the consistency of an MWAL outcome.
#[track_caller]
fn check_mwal(mdp: &TabularMdp, features: &Features, mu_e: &[f64], outcome: &BeyondOutcome, t: usize) -> f64 {
    assert_eq!(outcome.iterations, t);
    assert_eq!(outcome.history.len(), t);
    assert!((outcome.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    // Uniform over the T iterates: weight j is (times policy j was returned) / T.
    for (j, &w) in outcome.weights.iter().enumerate() {
        let count = outcome.history.iter().filter(|h| h.policy == Some(j)).count();
        assert!((w - count as f64 / t as f64).abs() < 1e-12);
    }
    // The mixture's feature expectations from mdp_core's Mixture.
    let mixture: Mixture = outcome.mixture().unwrap();
    let mu = mixture.feature_expectations(mdp, features).unwrap();
    let scale = 1.0 / (1.0 - mdp.gamma());
    for (a, b) in mu.iter().zip(outcome.point()) {
        assert!((a - b).abs() <= ROUND_OFF * scale, "{mu:?}");
    }
    game_margin(&mu, mu_e, mdp.gamma())
}

#[test]
fn mwal_margin_approaches_the_lp_game_value_within_the_mw_bound() {
    let planner = PolicyIteration::default();
    for seed in 0..3 {
        let (mdp, phi) = random_mdp(10 + seed, 12, 3, 4, 0.9);
        let mut rng = StdRng::seed_from_u64(200 + seed);
        // An expert of full support: its mu_E is interior, so B > 0 is typical.
        let mu_e = mu_expert_exact(&mdp, &phi, &random_stochastic(&mut rng, 12, 3)).unwrap();
        let b = lpal(&mdp, &phi, &mu_e, &LpalConfig::default()).unwrap().game_value.unwrap().lower;
        let mut gaps = Vec::new();
        for t in [30, 300, 3000] {
            let config = MwalConfig { epsilon: 0.1, iterations: Some(t) };
            let outcome = mwal(&mdp, &phi, &mu_e, &planner, &config).unwrap();
            let margin = check_mwal(&mdp, &phi, &mu_e, &outcome, t);
            // A mixture is a policy of the LP: its margin is at most the LP's optimum ...
            assert!(margin <= b + LP_TOL, "seed {seed}, T = {t}: margin {margin} > B = {b}");
            // ... and, with an exact planner, at most 4 Delta_T below it.
            let bound = mwal_regret_bound(4, t);
            assert!(margin >= b - bound - LP_TOL, "seed {seed}, T = {t}: margin {margin}, B = {b}, bound {bound}");
            // The run's own bracket contains the LP's value.
            let gv = outcome.game_value.unwrap();
            assert!((gv.lower - margin).abs() < 1e-9 && gv.upper >= b - LP_TOL, "{gv:?} vs B = {b}");
            gaps.push(b - margin);
        }
        assert!(gaps[2] < gaps[0], "seed {seed}: the gap to the game value did not shrink: {gaps:?}");
        assert!(gaps[2] <= 0.02, "seed {seed}: after 3000 iterations the gap is {}", gaps[2]);
    }
}

#[test]
fn mwal_on_a_gridworld_is_close_to_the_expert_on_the_true_reward() {
    // Footnote 7's w* is in the simplex; the mixture's guarantee holds for it.
    let world = gridworld(16, 8, 3);
    let (mdp, phi, w_star) = (world.mdp(), world.features(), world.true_weights());
    let mu_e = mu_expert_exact(mdp, phi, &optimal(mdp, phi, w_star)).unwrap();
    let t = 400;
    let outcome =
        mwal(mdp, phi, &mu_e, &PolicyIteration::default(), &MwalConfig { epsilon: 1.0, iterations: Some(t) }).unwrap();
    let margin = check_mwal(mdp, phi, &mu_e, &outcome, t);
    let b = lpal(mdp, phi, &mu_e, &LpalConfig::default()).unwrap().game_value.unwrap().lower;
    assert!(margin <= b + LP_TOL && margin >= b - mwal_regret_bound(4, t) - LP_TOL);
    let gain = (1.0 - mdp.gamma()) * (dot(w_star, &outcome.point()) - dot(w_star, &mu_e));
    assert!(gain >= margin - ROUND_OFF, "gain {gain} below the margin {margin}");
}

/// The soft Bellman residual of `values`, recomputed from the transition probabilities:
/// `max_s |log sum_a exp(R(s) + gamma sum_s' P(s' | s, a) V(s')) - V(s)|`, and the policy
/// `exp(Q - V)`.
fn soft_bellman(mdp: &TabularMdp, reward: &[f64], values: &[f64]) -> (f64, Vec<f64>) {
    let (n, a, gamma) = (mdp.n_states(), mdp.n_actions(), mdp.gamma());
    let mut residual: f64 = 0.0;
    let mut policy = Vec::with_capacity(n * a);
    for s in 0..n {
        let q: Vec<f64> = (0..a)
            .map(|action| reward[s] + gamma * (0..n).map(|t| mdp.probability(s, action, t) * values[t]).sum::<f64>())
            .collect();
        let max = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let lse = max + q.iter().map(|x| (x - max).exp()).sum::<f64>().ln();
        residual = residual.max((lse - values[s]).abs());
        policy.extend(q.iter().map(|x| (x - values[s]).exp()));
    }
    (residual, policy)
}

#[track_caller]
fn check_maxent(mdp: &TabularMdp, phi: &Features, mu_e: &[f64], tolerance: f64, max_iterations: usize) {
    let config = MaxEntConfig { tolerance, max_iterations, ..MaxEntConfig::default() };
    let outcome = maxent(mdp, phi, mu_e, &config).unwrap();
    assert!(outcome.converged, "not converged after {} steps: t = {}", outcome.iterations, outcome.distance());
    // Feature matching, with mu of the output policy from mdp_core.
    let mu = feature_expectations(mdp, phi, &outcome.policies[0]).unwrap();
    let gap = mu.iter().zip(mu_e).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
    assert!(gap <= tolerance * (1.0 + 1e-6), "||mu - mu_E|| = {gap}");
    assert!((outcome.history.last().unwrap().t - gap).abs() <= 1e-9 / (1.0 - mdp.gamma()));
    // The soft values for the learned w satisfy the soft Bellman equation, and the
    // output policy is exp(Q - V) for them.
    let reward = phi.reward(&outcome.w).unwrap();
    let soft_tolerance = 1e-10;
    let plan = soft_plan(mdp, &reward, soft_tolerance, None).unwrap();
    let r: Vec<f64> = (0..mdp.n_states()).map(|s| reward.get(s, 0)).collect();
    let (residual, exp_q_minus_v) = soft_bellman(mdp, &r, &plan.values);
    let max_r = r.iter().fold(0.0, |m: f64, x| m.max(x.abs()));
    let target = soft_tolerance * (max_r + (mdp.n_actions() as f64).ln());
    assert!(residual <= target + 1e-12, "soft Bellman residual {residual:e} above {target:e}");
    assert!((residual - plan.residual).abs() <= 1e-11, "{residual:e} vs the plan's {:e}", plan.residual);
    for s in 0..mdp.n_states() {
        for a in 0..mdp.n_actions() {
            let p = exp_q_minus_v[s * mdp.n_actions() + a];
            assert!((plan.policy.probability(s, a) - p).abs() <= 1e-8, "pi({a} | {s})");
            assert!((outcome.policies[0].probability(s, a) - p).abs() <= 1e-8, "output pi({a} | {s})");
        }
    }
}

#[test]
fn maxent_matches_attainable_feature_expectations_and_solves_the_soft_bellman_equation() {
    for seed in 0..3 {
        let (mdp, phi) = random_mdp(20 + seed, 12, 3, 3, 0.9);
        let mut rng = StdRng::seed_from_u64(300 + seed);
        let mu_e = mu_expert_exact(&mdp, &phi, &random_stochastic(&mut rng, 12, 3)).unwrap();
        check_maxent(&mdp, &phi, &mu_e, 1e-6, 2000);
    }
    // A gridworld with a stochastic expert (mu_E interior), gamma = 0.99.
    let world = gridworld(8, 4, 1);
    let mut rng = StdRng::seed_from_u64(7);
    let expert = random_stochastic(&mut rng, 64, 4);
    let mu_e = mu_expert_exact(world.mdp(), world.features(), &expert).unwrap();
    check_maxent(world.mdp(), world.features(), &mu_e, 1e-4, 2000);
}

#[test]
fn signed_weights_through_complement_features() {
    // w* of both signs, ||w*||_1 = 1: on [phi, 1 - phi] the weights [w+, w-] are in the
    // simplex, the game value is -min_pi (1 - gamma) ||mu - mu_E||_inf = 0 for an
    // attainable mu_E, and LPAL's policy is within |B| of the expert on w*.
    let (mdp, phi) = random_mdp(40, 15, 3, 3, 0.9);
    let w_star = [0.5, -0.3, -0.2];
    let mu_e = mu_expert_exact(&mdp, &phi, &optimal(&mdp, &phi, &w_star)).unwrap();
    let both = with_complements(&phi).unwrap();
    let mu_e2 = complement_expectations(&mu_e, mdp.gamma());
    let outcome = lpal(&mdp, &both, &mu_e2, &LpalConfig::default()).unwrap();
    let b = outcome.game_value.unwrap().lower;
    assert!(b.abs() <= LP_TOL, "B = {b}");
    let mu = feature_expectations(&mdp, &phi, &outcome.policies[0]).unwrap();
    let gain = (1.0 - mdp.gamma()) * (dot(&w_star, &mu) - dot(&w_star, &mu_e));
    assert!(gain >= b - LP_TOL, "gain {gain}, B = {b}");
    // The split weights order policies as w* does.
    let u = split_signed_weights(&w_star);
    let mu2 = feature_expectations(&mdp, &both, &outcome.policies[0]).unwrap();
    assert!(((dot(&u, &mu2) - dot(&u, &mu_e2)) - (dot(&w_star, &mu) - dot(&w_star, &mu_e))).abs() < 1e-9);
    // MWAL on the same features: its mixture is within its bound of that value.
    let t = 500;
    let config = MwalConfig { epsilon: 0.1, iterations: Some(t) };
    let outcome = mwal(&mdp, &both, &mu_e2, &PolicyIteration::default(), &config).unwrap();
    let margin = game_margin(&outcome.point(), &mu_e2, mdp.gamma());
    assert!(margin <= b + LP_TOL && margin >= b - mwal_regret_bound(6, t) - LP_TOL, "margin {margin}");
    let gain = (1.0 - mdp.gamma()) * (dot(&w_star, &outcome.point()[..3]) - dot(&w_star, &mu_e));
    assert!(gain >= margin - ROUND_OFF);
}

#[test]
fn bad_inputs_are_errors() {
    let (mdp, phi) = random_mdp(50, 5, 2, 2, 0.9);
    let planner = PolicyIteration::default();
    assert!(matches!(lpal(&mdp, &phi, &[1.0], &LpalConfig::default()), Err(IrlError::Length { .. })));
    assert!(matches!(
        mwal(&mdp, &phi, &[1.0, f64::NAN], &planner, &MwalConfig::default()),
        Err(IrlError::NonFinite { index: 1, .. })
    ));
    let bad = MwalConfig { iterations: Some(0), ..MwalConfig::default() };
    assert!(matches!(mwal(&mdp, &phi, &[1.0, 1.0], &planner, &bad), Err(IrlError::Config { .. })));
    let bad = MaxEntConfig { tolerance: -1.0, ..MaxEntConfig::default() };
    assert!(matches!(maxent(&mdp, &phi, &[1.0, 1.0], &bad), Err(IrlError::Config { name: "tolerance", .. })));
    let other = Features::state(4, 2, vec![0.5; 8]).unwrap();
    assert!(matches!(maxent(&mdp, &other, &[1.0, 1.0], &MaxEntConfig::default()), Err(IrlError::Length { .. })));
    // As for projection and max-margin: an mu_E whose distances would overflow.
    let huge = [1e300, -1e300];
    let refused = |r: Result<(), IrlError>| {
        matches!(r, Err(IrlError::TooLarge { what: "expert feature expectations", index: 0, .. }))
    };
    assert!(refused(lpal(&mdp, &phi, &huge, &LpalConfig::default()).map(drop)));
    assert!(refused(mwal(&mdp, &phi, &huge, &planner, &MwalConfig::default()).map(drop)));
    assert!(refused(maxent(&mdp, &phi, &huge, &MaxEntConfig::default()).map(drop)));
}
