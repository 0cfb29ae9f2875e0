//! Value iteration against policy iteration against closed forms and exact evaluation.

use mdp_core::{Evaluator, Policy, Reward, TabularMdp, Transition, policy_reward};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use solvers::{Plan, Planner, PolicyIteration, SWITCH_THRESHOLD, ValueIteration, bellman_backup, q_values};

/// Relative slack for rounding, on top of every certified bound: values are sums of up
/// to `1 / (1 - gamma)` terms, each exact to about `1e-16`.
const ROUNDING: f64 = 1e-11;

fn t(state: usize, action: usize, next_state: usize, probability: f64) -> Transition {
    Transition { state, action, next_state, probability }
}

fn max_abs_diff(x: &[f64], y: &[f64]) -> f64 {
    assert_eq!(x.len(), y.len());
    x.iter().zip(y).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
}

/// Exact `V^pi` by sparse LU.
fn exact_values(mdp: &TabularMdp, reward: &Reward, policy: &Policy) -> Vec<f64> {
    Evaluator::new(mdp).unwrap().factorize(policy).unwrap().values_for(&policy_reward(reward, policy))
}

/// The value scale `max|R| / (1 - gamma)` that tolerances are relative to.
fn value_scale(mdp: &TabularMdp, reward: &Reward) -> f64 {
    reward.max_abs() / (1.0 - mdp.gamma())
}

/// A random MDP: 1 to 30 states, 1 to 6 actions (sometimes 9 or 10, past the fixed-width
/// kernels), 1 to 4 successors per `(s, a)`, a discount among `0, 0.5, 0.9, 0.99` or
/// uniform, and a state or state-action reward in `[-1, 1]` times `10^k`, `k` in `-3..=3`.
fn random_problem(seed: u64) -> (TabularMdp, Reward) {
    let mut rng = StdRng::seed_from_u64(seed);
    let n = rng.random_range(1..=30usize);
    let n_actions = if rng.random_bool(0.15) { rng.random_range(9..=10usize) } else { rng.random_range(1..=6usize) };
    let gamma = match rng.random_range(0..5) {
        0 => 0.0,
        1 => 0.5,
        2 => 0.9,
        3 => 0.99,
        _ => rng.random_range(0.0..0.99),
    };
    let mut transitions = Vec::new();
    for s in 0..n {
        for a in 0..n_actions {
            let m = rng.random_range(1..=n.min(4));
            let next: Vec<usize> = (0..m).map(|_| rng.random_range(0..n)).collect();
            let weights: Vec<f64> = (0..m).map(|_| rng.random_range(0.05..1.0)).collect();
            let total: f64 = weights.iter().sum();
            transitions.extend(next.iter().zip(&weights).map(|(&s2, w)| t(s, a, s2, w / total)));
        }
    }
    let mdp = TabularMdp::new(n, n_actions, gamma, vec![1.0 / n as f64; n], transitions).unwrap();
    let scale = 10f64.powi(rng.random_range(-3..=3));
    let reward = if rng.random_bool(0.5) {
        Reward::State((0..n).map(|_| scale * rng.random_range(-1.0..1.0)).collect())
    } else {
        Reward::StateAction {
            n_actions,
            values: (0..n * n_actions).map(|_| scale * rng.random_range(-1.0..1.0)).collect(),
        }
    };
    (mdp, reward)
}

/// Checks a value-iteration plan against the optimal values `v_star`: the values and the
/// policy's exact values are within the certified bounds, which are within the target.
#[track_caller]
fn check_vi_plan(mdp: &TabularMdp, reward: &Reward, plan: &Plan, tolerance: f64, v_star: &[f64], what: &str) {
    let scale = value_scale(mdp, reward);
    let target = tolerance * scale;
    let slack = ROUNDING * scale;
    assert!(plan.suboptimality <= target, "{what}: bound {} above target {target}", plan.suboptimality);
    let value_error = max_abs_diff(&plan.values, v_star);
    assert!(value_error <= target + slack, "{what}: values off by {value_error}, target {target}");
    let v_pi = exact_values(mdp, reward, &plan.policy);
    for (s, (x, y)) in v_star.iter().zip(&v_pi).enumerate() {
        let loss = x - y;
        assert!(loss >= -slack, "{what}: state {s}: V^pi exceeds V* by {}", -loss);
        assert!(
            loss <= plan.suboptimality + slack,
            "{what}: state {s}: loss {loss} above the bound {}",
            plan.suboptimality
        );
    }
    // The policy is greedy w.r.t. the returned values (which are the final iterate shifted
    // by a constant), up to rounding.
    let q = q_values(mdp, reward, &plan.values).unwrap();
    let actions = plan.policy.as_deterministic().unwrap();
    for (s, row) in q.chunks_exact(mdp.n_actions()).enumerate() {
        let best = row.iter().fold(f64::NEG_INFINITY, |m, &x| m.max(x));
        assert!(row[actions[s]] >= best - slack, "{what}: state {s}: action {} is not greedy", actions[s]);
    }
}

/// Two states, `gamma = 0.9`. State 0: action 0 stays and pays 1, action 1 moves to 1
/// and pays 0. State 1: action 0 pays 2 and stays with probability 1/2 (else goes to 0),
/// action 1 pays 0 and moves to 0.
///
/// Policy (move, stay): `V(0) = gamma V(1)`, `V(1) = 2 + gamma (V(1) + V(0)) / 2`, so
/// `V(1) (1 - gamma / 2 - gamma^2 / 2) = 2`: `V*(1) = 2 / 0.145 = 13.7931..`,
/// `V*(0) = 0.9 V*(1) = 12.4137..`. It is optimal: `Q(0, stay) = 1 + 0.9 V*(0) = 12.17 <
/// V*(0)` and `Q(1, move) = 0.9 V*(0) = 11.17 < V*(1)`.
fn chain() -> (TabularMdp, Reward, [f64; 2]) {
    let gamma = 0.9;
    let mdp = TabularMdp::new(
        2,
        2,
        gamma,
        vec![1.0, 0.0],
        [t(0, 0, 0, 1.0), t(0, 1, 1, 1.0), t(1, 0, 1, 0.5), t(1, 0, 0, 0.5), t(1, 1, 0, 1.0)],
    )
    .unwrap();
    let reward = Reward::StateAction { n_actions: 2, values: vec![1.0, 0.0, 2.0, 0.0] };
    let v1 = 2.0 / (1.0 - gamma / 2.0 - gamma * gamma / 2.0);
    (mdp, reward, [gamma * v1, v1])
}

#[test]
fn the_two_state_chain_matches_its_closed_form() {
    let (mdp, reward, v_star) = chain();
    let exact = PolicyIteration::default().plan(&mdp, &reward, None).unwrap();
    assert_eq!(exact.policy.as_deterministic(), Some(&[1, 0][..]));
    assert!(max_abs_diff(&exact.values, &v_star) < 1e-12, "{:?} against {v_star:?}", exact.values);
    assert!(exact.suboptimality < 1e-12);
    // Greedy from zero values takes the immediate reward (stay, stay): one improvement.
    assert_eq!(exact.iterations, 2);
    for tolerance in [1e-3, 1e-6, 1e-10] {
        let plan = ValueIteration { tolerance, ..ValueIteration::default() }.plan(&mdp, &reward, None).unwrap();
        check_vi_plan(&mdp, &reward, &plan, tolerance, &v_star, &format!("tolerance {tolerance}"));
        assert_eq!(plan.policy, exact.policy);
    }
}

#[test]
fn value_iteration_agrees_with_policy_iteration_on_random_mdps() {
    for seed in 0..50 {
        let (mdp, reward) = random_problem(seed);
        let what =
            format!("seed {seed} ({} states, {} actions, gamma {})", mdp.n_states(), mdp.n_actions(), mdp.gamma());
        let exact = PolicyIteration::default().plan(&mdp, &reward, None).unwrap();
        let scale = value_scale(&mdp, &reward);
        // Policy iteration's certificate (bound 3 of the crate docs) is about its switching threshold.
        let pi_bound = SWITCH_THRESHOLD * scale / (1.0 - mdp.gamma()) + ROUNDING * scale;
        assert!(
            exact.suboptimality <= pi_bound,
            "{what}: policy iteration bound {} above {pi_bound}",
            exact.suboptimality
        );
        let v_star = &exact.values;
        // Its values are its policy's and satisfy the Bellman equation.
        assert!(max_abs_diff(v_star, &exact_values(&mdp, &reward, &exact.policy)) <= ROUNDING * scale, "{what}");
        assert!(bellman_backup(&mdp, &reward, v_star).unwrap().residual() <= 1e-10 * scale, "{what}");

        for tolerance in [1e-2, 1e-8] {
            let vi = ValueIteration { tolerance, ..ValueIteration::default() };
            let plan = vi.plan(&mdp, &reward, None).unwrap();
            check_vi_plan(&mdp, &reward, &plan, tolerance, v_star, &format!("{what}, tolerance {tolerance}"));
            // Both policies' exact values agree within the value-iteration bound.
            let gap = max_abs_diff(&exact_values(&mdp, &reward, &plan.policy), v_star);
            assert!(gap <= plan.suboptimality + ROUNDING * scale, "{what}: policies differ by {gap}");
        }
    }
}

#[test]
fn warm_starts_give_the_same_answers() {
    for seed in 100..120 {
        let (mdp, reward) = random_problem(seed);
        let what = format!("seed {seed}");
        let exact = PolicyIteration::default().plan(&mdp, &reward, None).unwrap();
        let scale = value_scale(&mdp, &reward);
        let vi = ValueIteration { tolerance: 1e-8, ..ValueIteration::default() };

        // From the solution itself: the first check passes.
        let plan = vi.plan(&mdp, &reward, Some(&exact.values)).unwrap();
        assert_eq!(plan.iterations, 1, "{what}");
        check_vi_plan(&mdp, &reward, &plan, 1e-8, &exact.values, &what);
        let again = PolicyIteration::default().plan(&mdp, &reward, Some(&exact.values)).unwrap();
        assert_eq!(again.iterations, 1, "{what}");
        assert!(max_abs_diff(&again.values, &exact.values) <= ROUNDING * scale, "{what}");

        // From arbitrary values, up to 5 times the value scale either way.
        let mut rng = StdRng::seed_from_u64(seed);
        let start: Vec<f64> = (0..mdp.n_states()).map(|_| 5.0 * scale * rng.random_range(-1.0..1.0)).collect();
        let plan = vi.plan(&mdp, &reward, Some(&start)).unwrap();
        check_vi_plan(&mdp, &reward, &plan, 1e-8, &exact.values, &format!("{what}, warm"));
        let warm = PolicyIteration::default().plan(&mdp, &reward, Some(&start)).unwrap();
        assert!(max_abs_diff(&warm.values, &exact.values) <= 1e-9 * scale, "{what}, warm policy iteration");
    }
}

#[test]
fn loose_tolerances_still_certify_the_policy() {
    // A 40-state ring with a slip, gamma = 0.99 and one rewarded state: with a loose
    // tolerance the bound is far from zero and must still hold state by state.
    let n = 40;
    let mut transitions = Vec::new();
    for s in 0..n {
        for (a, step) in [(0, 1), (1, n - 1)] {
            transitions.push(t(s, a, (s + step) % n, 0.8));
            transitions.push(t(s, a, (s + n - step) % n, 0.2));
        }
    }
    let mdp = TabularMdp::new(n, 2, 0.99, vec![1.0 / n as f64; n], transitions).unwrap();
    let reward = Reward::State((0..n).map(|s| if s == 17 { 1.0 } else { 0.0 }).collect());
    let exact = PolicyIteration::default().plan(&mdp, &reward, None).unwrap();
    for tolerance in [0.3, 0.1, 1e-2, 1e-4] {
        let plan = ValueIteration { tolerance, ..ValueIteration::default() }.plan(&mdp, &reward, None).unwrap();
        check_vi_plan(&mdp, &reward, &plan, tolerance, &exact.values, &format!("tolerance {tolerance}"));
    }
}
