//! Fixtures shared by the unit tests of this crate.

use mdp_core::{Features, TabularMdp, Transition};

/// Two states; action 0 stays, action 1 switches; start in state 0; one-hot features.
pub(crate) fn two_states() -> (TabularMdp, Features) {
    let t = |state, action, next_state| Transition { state, action, next_state, probability: 1.0 };
    let mdp = TabularMdp::new(2, 2, 0.9, vec![1.0, 0.0], [t(0, 0, 0), t(0, 1, 1), t(1, 0, 1), t(1, 1, 0)]).unwrap();
    (mdp, Features::from_rows(&[vec![1.0, 0.0], vec![0.0, 1.0]]).unwrap())
}
