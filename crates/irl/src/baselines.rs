//! The three baselines of Fig. 4 (Sec. 5.1), learned from the expert's actions:
//! "mimic the expert", "parameterized policy stochastic" and "parameterized policy
//! majority vote".

use mdp_core::{Policy, Trajectory};

use crate::error::{IrlError, Result};

/// Counts of the expert's actions per group (`group[s]` for the state `s` visited).
fn action_counts(
    demonstrations: &[Trajectory],
    group: impl Fn(usize) -> usize,
    n_groups: usize,
    n_states: usize,
    n_actions: usize,
) -> Result<Vec<u64>> {
    if demonstrations.is_empty() {
        return Err(IrlError::Empty("set of demonstrations"));
    }
    if n_actions == 0 {
        return Err(IrlError::Empty("action set"));
    }
    let mut counts = vec![0u64; n_groups * n_actions];
    for (i, trajectory) in demonstrations.iter().enumerate() {
        trajectory.validate(i, n_states, n_actions)?;
        let actions = trajectory.actions.as_ref().ok_or(IrlError::MissingActions(i))?;
        for (&s, &a) in trajectory.states.iter().zip(actions) {
            counts[group(s) * n_actions + a] += 1;
        }
    }
    Ok(counts)
}

/// The most frequent action of a row of counts (ties to the lowest index), or
/// `None` if the row is all zero.
fn majority(row: &[u64]) -> Option<usize> {
    let (best, &count) = row.iter().enumerate().rev().max_by_key(|(_, c)| **c)?;
    (count > 0).then_some(best)
}

/// A policy from per-state rows: deterministic if every row is, else a table.
fn policy_from_rows(rows: Vec<Row>, n_actions: usize) -> Result<Policy> {
    if rows.iter().all(|r| matches!(r, Row::Action(_))) {
        let actions = rows.iter().map(|r| if let Row::Action(a) = r { *a } else { unreachable!() }).collect();
        return Ok(Policy::deterministic(actions, n_actions)?);
    }
    let mut table = Vec::with_capacity(rows.len() * n_actions);
    for row in rows {
        match row {
            Row::Action(a) => table.extend((0..n_actions).map(|b| if a == b { 1.0 } else { 0.0 })),
            Row::Uniform => table.extend(std::iter::repeat_n(1.0 / n_actions as f64, n_actions)),
            Row::Frequencies(f) => table.extend(f),
        }
    }
    Ok(Policy::stochastic(table, n_actions)?)
}

enum Row {
    Action(usize),
    Uniform,
    Frequencies(Vec<f64>),
}

/// "Mimic the expert" (Sec. 5.1): in a state where the expert was observed, the
/// action it took there (the most frequent one if several, ties to the lowest
/// index); elsewhere the uniformly random action. Deterministic if every state was
/// seen, else a stochastic table with uniform rows for the unseen states.
///
/// Errors if there is no demonstration, one lacks actions, or a state or action is
/// out of range.
pub fn mimic(demonstrations: &[Trajectory], n_states: usize, n_actions: usize) -> Result<Policy> {
    if n_states == 0 {
        return Err(IrlError::Empty("state set"));
    }
    let counts = action_counts(demonstrations, |s| s, n_states, n_states, n_actions)?;
    let rows = counts.chunks_exact(n_actions).map(|row| majority(row).map_or(Row::Uniform, Row::Action)).collect();
    policy_from_rows(rows, n_actions)
}

/// Checks `regions` (not empty, every id below `regions.len()`, so that the counts
/// take at most a table of the states' size) and returns the number of regions,
/// `max + 1`.
fn region_count(regions: &[usize]) -> Result<usize> {
    let n_states = regions.len();
    if let Some((state, &region)) = regions.iter().enumerate().find(|(_, r)| **r >= n_states) {
        return Err(IrlError::Region { state, region, n_states });
    }
    regions.iter().max().map(|m| m + 1).ok_or(IrlError::Empty("region map"))
}

/// "Parameterized policy stochastic" (Sec. 5.1): in each region (macrocell,
/// `regions[s]` for state `s`) the empirical frequencies of the expert's actions
/// there; uniform in regions the expert never visited.
///
/// Errors if there is no demonstration, one lacks actions, a state or action is out
/// of range, `regions` is empty, or a region id is not below `regions.len()` (the
/// number of states: [`IrlError::Region`]).
pub fn parameterized_stochastic(demonstrations: &[Trajectory], regions: &[usize], n_actions: usize) -> Result<Policy> {
    let n_regions = region_count(regions)?;
    let counts = action_counts(demonstrations, |s| regions[s], n_regions, regions.len(), n_actions)?;
    let per_region: Vec<Option<Vec<f64>>> = counts
        .chunks_exact(n_actions)
        .map(|row| {
            let total: u64 = row.iter().sum();
            (total > 0).then(|| row.iter().map(|&c| c as f64 / total as f64).collect())
        })
        .collect();
    let rows = regions.iter().map(|&r| per_region[r].clone().map_or(Row::Uniform, Row::Frequencies)).collect();
    policy_from_rows(rows, n_actions)
}

/// "Parameterized policy majority vote" (Sec. 5.1): in each region the expert's most
/// frequent action there (ties to the lowest index), deterministically; uniform in
/// regions the expert never visited.
///
/// Errors as [`parameterized_stochastic`].
pub fn parameterized_majority(demonstrations: &[Trajectory], regions: &[usize], n_actions: usize) -> Result<Policy> {
    let n_regions = region_count(regions)?;
    let counts = action_counts(demonstrations, |s| regions[s], n_regions, regions.len(), n_actions)?;
    let per_region: Vec<Option<usize>> = counts.chunks_exact(n_actions).map(majority).collect();
    let rows = regions.iter().map(|&r| per_region[r].map_or(Row::Uniform, Row::Action)).collect();
    policy_from_rows(rows, n_actions)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mdp_core::MdpError;

    const TOL: f64 = 1e-12;

    fn demo(states: Vec<usize>, actions: Vec<usize>) -> Trajectory {
        Trajectory { states, actions: Some(actions) }
    }

    #[track_caller]
    fn check_row(policy: &Policy, state: usize, expected: &[f64]) {
        for (a, &p) in expected.iter().enumerate() {
            assert!(
                (policy.probability(state, a) - p).abs() < TOL,
                "state {state}: pi({a}) = {}",
                policy.probability(state, a)
            );
        }
    }

    #[test]
    fn baselines_on_a_known_case() {
        // 4 states, 3 actions. State 0 seen with actions 1, 2 (a tie: lowest index,
        // 1), state 1 with 2 twice and 0 once; states 2 and 3 never.
        let demos = [demo(vec![0, 1, 1], vec![2, 2, 0]), demo(vec![0, 1], vec![1, 2])];
        let third = 1.0 / 3.0;
        let p = mimic(&demos, 4, 3).unwrap();
        assert!(p.as_deterministic().is_none());
        check_row(&p, 0, &[0.0, 1.0, 0.0]);
        check_row(&p, 1, &[0.0, 0.0, 1.0]);
        check_row(&p, 2, &[third, third, third]);
        check_row(&p, 3, &[third, third, third]);
        // Every state seen: a deterministic policy.
        let p = mimic(&demos, 2, 3).unwrap();
        assert_eq!(p.as_deterministic(), Some(&[1, 2][..]));

        // Regions {0, 1} -> 0, {2, 3} -> 1. Region 0 saw actions 2, 2, 0, 1, 2.
        let regions = [0, 0, 1, 1];
        let p = parameterized_stochastic(&demos, &regions, 3).unwrap();
        for s in 0..2 {
            check_row(&p, s, &[0.2, 0.2, 0.6]);
        }
        check_row(&p, 3, &[third, third, third]);
        let p = parameterized_majority(&demos, &regions, 3).unwrap();
        check_row(&p, 0, &[0.0, 0.0, 1.0]);
        check_row(&p, 1, &[0.0, 0.0, 1.0]);
        check_row(&p, 2, &[third, third, third]);
        // Every region seen: deterministic; a tie goes to the lowest action.
        let tie = [demo(vec![0, 2], vec![1, 0]), demo(vec![1, 3], vec![0, 1])];
        let p = parameterized_majority(&tie, &regions, 3).unwrap();
        assert_eq!(p.as_deterministic(), Some(&[0, 0, 0, 0][..]));
    }

    #[test]
    fn baselines_need_actions_and_valid_indices() {
        let no_actions = Trajectory { states: vec![0, 1], actions: None };
        let ok = demo(vec![0], vec![0]);
        assert!(matches!(mimic(&[ok.clone(), no_actions.clone()], 2, 2), Err(IrlError::MissingActions(1))));
        assert!(matches!(
            parameterized_stochastic(std::slice::from_ref(&no_actions), &[0, 0], 2),
            Err(IrlError::MissingActions(0))
        ));
        assert!(matches!(parameterized_majority(&[no_actions], &[0, 0], 2), Err(IrlError::MissingActions(0))));
        assert!(matches!(mimic(&[], 2, 2), Err(IrlError::Empty(_))));
        assert!(matches!(parameterized_majority(std::slice::from_ref(&ok), &[], 2), Err(IrlError::Empty(_))));
        let err = mimic(&[demo(vec![0, 7], vec![0, 0])], 2, 2).unwrap_err();
        assert!(matches!(err, IrlError::Mdp(MdpError::StateIndex { state: 7, .. })), "{err:?}");
        let err = parameterized_stochastic(&[demo(vec![0], vec![3])], &[0, 1], 2).unwrap_err();
        assert!(matches!(err, IrlError::Mdp(MdpError::ActionIndex { action: 3, .. })), "{err:?}");
        assert_eq!(
            mimic(&[Trajectory { states: vec![0], actions: None }], 1, 1).unwrap_err().to_string(),
            "trajectory 0 has no actions, but the baselines learn the expert's actions"
        );
        // A region id at or above the number of states: an error, not a wrapped
        // `max + 1` (usize::MAX) or a table of max-id rows.
        for (regions, state, region) in [([usize::MAX, 0], 0, usize::MAX), ([1, 2], 1, 2)] {
            for method in [parameterized_majority, parameterized_stochastic] {
                let err = method(std::slice::from_ref(&ok), &regions, 2).unwrap_err();
                assert!(
                    matches!(err, IrlError::Region { state: s, region: r, n_states: 2 } if s == state && r == region)
                );
            }
        }
    }
}
