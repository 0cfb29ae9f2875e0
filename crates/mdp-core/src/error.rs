//! The one error type of `mdp-core`.

/// Everything that can be wrong with an MDP, a feature map, a policy or a trajectory
/// handed to this crate.
///
/// Messages are lowercase and name the offending value and where it is, so that a
/// command-line tool can print them as they are.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MdpError {
    /// The MDP has no state or no action.
    #[error("an mdp needs at least one state and one action, got {n_states} states and {n_actions} actions")]
    Empty {
        /// Number of states given.
        n_states: usize,
        /// Number of actions given.
        n_actions: usize,
    },
    /// More states than the successor index type holds.
    #[error("{n_states} states is more than the supported maximum of {max}")]
    TooManyStates {
        /// Number of states given.
        n_states: usize,
        /// Largest supported number of states.
        max: usize,
    },
    /// The discount factor is not in `[0, 1)`.
    #[error("discount {0:?} is not in [0, 1)")]
    Discount(f64),
    /// A transition names a state or an action that does not exist.
    #[error("transition {index}: {what} {value} is out of range (there are {bound})")]
    TransitionIndex {
        /// Position of the transition in the input.
        index: usize,
        /// `"state"`, `"action"` or `"next state"`.
        what: &'static str,
        /// The offending index.
        value: usize,
        /// The number of states or actions.
        bound: usize,
    },
    /// A transition probability is NaN, infinite, negative or above one.
    #[error(
        "transition {index} (state {state}, action {action}, next state {next_state}): probability {probability:?} is not in [0, 1]"
    )]
    Probability {
        /// Position of the transition in the input.
        index: usize,
        /// Source state.
        state: usize,
        /// Action.
        action: usize,
        /// Destination state.
        next_state: usize,
        /// The offending value.
        probability: f64,
    },
    /// The probabilities of one `(state, action)` row do not sum to one.
    #[error("transition row (state {state}, action {action}) sums to {sum:?}, expected 1")]
    RowSum {
        /// Source state.
        state: usize,
        /// Action.
        action: usize,
        /// The sum found.
        sum: f64,
    },
    /// No transition is given for one `(state, action)` pair.
    #[error(
        "transition row (state {state}, action {action}) is missing: every state needs a distribution over next states for every action"
    )]
    MissingRow {
        /// Source state.
        state: usize,
        /// Action.
        action: usize,
    },
    /// The initial distribution has the wrong length.
    #[error("initial distribution has {got} entries, expected {expected} (one per state)")]
    InitialLength {
        /// Entries given.
        got: usize,
        /// Number of states.
        expected: usize,
    },
    /// An entry of a distribution is NaN, infinite or negative.
    #[error("{what} entry {index} is {value:?}, expected a finite non-negative probability")]
    DistributionEntry {
        /// Which distribution.
        what: &'static str,
        /// Position of the entry.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A distribution does not sum to one.
    #[error("{what} sums to {sum:?}, expected 1")]
    DistributionSum {
        /// Which distribution.
        what: &'static str,
        /// The sum found.
        sum: f64,
    },
    /// A feature array has the wrong size.
    #[error("{what} has {got} values, expected {expected}")]
    Length {
        /// Which array.
        what: &'static str,
        /// Values given.
        got: usize,
        /// Values expected.
        expected: usize,
    },
    /// One state's feature row has the wrong length.
    #[error("features of state {state} have {got} values, expected {expected}")]
    FeatureRowLength {
        /// The state.
        state: usize,
        /// Values given.
        got: usize,
        /// Values expected (`k`).
        expected: usize,
    },
    /// A feature value is NaN, infinite or outside `[0, 1]`.
    #[error("feature {feature} of {row} is {value:?}, expected a value in [0, 1]")]
    FeatureValue {
        /// `"state 3"` or `"state 3, action 1"`.
        row: String,
        /// Feature index.
        feature: usize,
        /// The offending value.
        value: f64,
    },
    /// A sparse feature row names a feature index `>= k`.
    #[error("feature {feature} of {row} is out of range (there are {n_features} features)")]
    FeatureIndex {
        /// `"state 3"` or `"state 3, action 1"`.
        row: String,
        /// The offending index.
        feature: usize,
        /// `k`.
        n_features: usize,
    },
    /// A sparse feature row lists the same feature twice.
    #[error("feature {feature} of {row} is given twice")]
    DuplicateFeature {
        /// `"state 3"` or `"state 3, action 1"`.
        row: String,
        /// The repeated index.
        feature: usize,
    },
    /// A sparse feature map has the wrong number of rows.
    #[error("feature map has {got} rows, expected {expected}")]
    FeatureRows {
        /// Rows given.
        got: usize,
        /// One per state (or per `(state, action)`).
        expected: usize,
    },
    /// More features than the sparse index type holds.
    #[error("{n_features} features is more than the supported maximum of {max} for sparse features")]
    TooManyFeatures {
        /// Number of features given.
        n_features: usize,
        /// Largest supported number.
        max: usize,
    },
    /// Finite reward weights whose reward `w . phi` overflows.
    #[error("reward weights overflow: w . phi is not finite (weight {index}, the largest, is {value:e})")]
    WeightOverflow {
        /// Position of the largest weight in magnitude.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A reward weight is NaN or infinite.
    #[error("reward weight {index} is {value:?}, expected a finite number")]
    Weight {
        /// Position of the weight.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A policy or trajectory names an action that does not exist.
    #[error("{what}: action {action} is out of range (there are {n_actions} actions)")]
    ActionIndex {
        /// Where the action was found.
        what: String,
        /// The offending action.
        action: usize,
        /// Number of actions.
        n_actions: usize,
    },
    /// A trajectory names a state that does not exist.
    #[error("{what}: state {state} is out of range (there are {n_states} states)")]
    StateIndex {
        /// Where the state was found.
        what: String,
        /// The offending state.
        state: usize,
        /// Number of states.
        n_states: usize,
    },
    /// Two objects that must agree on a size do not.
    #[error("{what}: {got} does not match {expected}")]
    Mismatch {
        /// What disagrees.
        what: &'static str,
        /// Size found.
        got: usize,
        /// Size expected.
        expected: usize,
    },
    /// A vector that must be finite holds NaN or an infinity.
    #[error("{what} entry {index} is {value:?}, expected a finite number")]
    NonFinite {
        /// What holds it.
        what: &'static str,
        /// Its position.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// A trajectory set, trajectory or mixture is empty.
    #[error("{0} is empty")]
    NoData(&'static str),
    /// A trajectory has no state.
    #[error("trajectory {0} is empty")]
    EmptyTrajectory(usize),
    /// A trajectory's actions and states differ in number.
    #[error("trajectory {trajectory} has {actions} actions for {states} states, expected one action per state")]
    ActionCount {
        /// The trajectory.
        trajectory: usize,
        /// Number of actions.
        actions: usize,
        /// Number of states.
        states: usize,
    },
    /// State-action features need the actions of a trajectory.
    #[error("trajectory {0} has no actions, but the features depend on the action")]
    MissingActions(usize),
    /// A parameter is outside its domain.
    #[error("{name} = {} is invalid: {why}", crate::shown(*value))]
    Parameter {
        /// Parameter name.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is expected.
        why: &'static str,
    },
    /// The sparse LU factorisation of `I - gamma P_pi^T` failed.
    #[error("sparse lu factorisation of I - gamma P_pi^T failed: {0}")]
    Factorization(String),
}

/// `Result` with [`MdpError`].
pub type Result<T, E = MdpError> = std::result::Result<T, E>;

/// `x` as the error messages of these crates write it: as written (`5`, `2.5`) between
/// `1e-4` and `1e16`, in exponent form outside (`1e308`), where `{}` would print every
/// digit (309 of them for `1e308`, 300 zeros for `1e-300`).
///
/// ```
/// assert_eq!(mdp_core::shown(2.5), "2.5");
/// assert_eq!(mdp_core::shown(1e308), "1e308");
/// assert_eq!(mdp_core::shown(-3e-7), "-3e-7");
/// ```
pub fn shown(x: f64) -> String {
    if x == 0.0 || (1e-4..1e16).contains(&x.abs()) { format!("{x}") } else { format!("{x:e}") }
}
