//! Property-based checks of the file loaders (issue #6; docs/verification.md).
//!
//! - `loaders`: arbitrary bytes and mutated valid files (JSON MDPs, `.npz` MDPs,
//!   demonstrations, weights) never panic `apprentice::format::{read_mdp, read_demos,
//!   read_weights}`: each returns `Ok` or an error naming the file, and arbitrary bytes
//!   and corrupted files are errors. Valid files round-trip.
//!
//! The mutations: byte level (flip, delete, insert, duplicate, truncate), token level
//! (a number replaced by an edge case), JSON-value level (a node replaced, removed or
//! duplicated, an unknown field added) and, for `.npz`, array level (dtype, byte order,
//! memory order, shape, length of the data, values, missing and extra arrays), written
//! into a well-formed zip so that the reader gets past the archive layer.
//!
//! Two input families are left out because they are known to crash the loaders (see
//! docs/verification.md, "Known gaps"): counts above [`MAX_COUNT`] (`TabularMdp::new`
//! allocates `n_actions` floats before checking any row, so a 100-byte file declaring
//! 10^11 actions aborts on allocation failure), and `.npz` shapes whose element count
//! overflows 64 bits (`read_npz` indexes an empty `P` and panics).
//!
//! Case counts: `PROPTEST_CASES` (default below); seed: `PROPTEST_RNG_SEED`. The
//! workspace's `mdp_core::testing` strategies are not reachable from the root package
//! without a dev-dependency on `mdp-core` with its `testing` feature, so the few valid
//! files this needs are generated here.

use std::io::Write;
use std::path::Path;

use apprentice::format::{
    FormatError, demos_to_json, mdp_json_bytes, mdp_to_json, mdp_to_json_sparse, read_demos, read_mdp, read_weights,
};
use mdp_core::{Features, TabularMdp, Trajectory, Transition};
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, RngSeed};
use serde_json::Value;

/// Cases under `cargo test` (`cargo xtask prop` runs more).
const LOADERS_CASES: u32 = 512;
/// The largest integer a token mutation writes (see the module documentation).
const MAX_COUNT: u64 = 10_000;

/// `PROPTEST_CASES` / `PROPTEST_RNG_SEED` as in `mdp_core::testing::config`.
fn config(default_cases: u32) -> Config {
    let cases = std::env::var("PROPTEST_CASES").ok().and_then(|v| v.trim().parse().ok()).unwrap_or(default_cases);
    let mut config = Config { cases, failure_persistence: None, ..Config::default() };
    let seed = match std::env::var("PROPTEST_RNG_SEED").ok().and_then(|v| v.trim().parse().ok()) {
        Some(seed) => seed,
        None => {
            config.rng_seed = RngSeed::Fixed(2004);
            2004
        }
    };
    eprintln!("proptest: {} cases, seed {seed} (replay with PROPTEST_RNG_SEED={seed})", config.cases);
    config
}

// ---------------------------------------------------------------------------------
// Valid files

/// A small valid MDP: 1 to 5 states, 1 to 3 actions, 1 to 3 features.
#[derive(Debug, Clone)]
struct Small {
    mdp: TabularMdp,
    features: Features,
    weights: Option<Vec<f64>>,
}

fn small_mdp() -> impl Strategy<Value = Small> {
    (1..=5usize, 1..=3usize, 1..=3usize, 0.0..0.99f64).prop_flat_map(|(n, m, k, gamma)| {
        let row = proptest::collection::vec((0..n, 0.05..=1.0f64), 1..=n.min(3));
        (
            proptest::collection::vec(row, n * m),
            proptest::collection::vec(0.01..=1.0f64, n),
            proptest::collection::vec(prop_oneof![Just(0.0), Just(1.0), 0.0..=1.0f64], n * k),
            proptest::option::of(proptest::collection::vec(-1.0..=1.0f64, k)),
        )
            .prop_map(move |(rows, initial, phi, weights)| {
                let mut transitions = Vec::new();
                for (row, entries) in rows.iter().enumerate() {
                    // One entry per successor: `TabularMdp` adds up repeated entries, and
                    // a sum that rounds above 1 is written out as a probability the
                    // readers reject (docs/verification.md, "Known gaps").
                    let mut merged = std::collections::BTreeMap::new();
                    entries.iter().for_each(|&(next, w)| *merged.entry(next).or_insert(0.0) += w);
                    let total: f64 = merged.values().sum();
                    for (&next_state, &w) in &merged {
                        transitions.push(Transition {
                            state: row / m,
                            action: row % m,
                            next_state,
                            probability: w / total,
                        });
                    }
                }
                let total: f64 = initial.iter().sum();
                let initial = initial.iter().map(|x| x / total).collect();
                let mdp = TabularMdp::new(n, m, gamma, initial, transitions).unwrap();
                Small { mdp, features: Features::state(n, k, phi).unwrap(), weights }
            })
    })
}

/// The JSON file of `small`, with the sparse form of the features when its number of
/// states is odd (so both forms are mutated).
fn mdp_json(small: &Small) -> Vec<u8> {
    let to_json = if small.mdp.n_states() % 2 == 1 { mdp_to_json_sparse } else { mdp_to_json };
    mdp_json_bytes(&to_json(&small.mdp, &small.features, small.weights.as_deref()))
}

/// Valid demonstrations for an MDP's sizes: 1 to 4 trajectories of 1 to 6 steps, with
/// or without actions, some with per-step features.
fn demos(n: usize, m: usize, k: usize) -> impl Strategy<Value = Vec<u8>> {
    let step = (0..n, 0..m, proptest::collection::vec(0.0..=1.0f64, k));
    let trajectory = (proptest::collection::vec(step, 1..=6), any::<bool>(), any::<bool>());
    proptest::collection::vec(trajectory, 1..=4).prop_map(|ts| {
        let trajectories: Vec<Trajectory> = ts
            .iter()
            .map(|(steps, with_actions, _)| Trajectory {
                states: steps.iter().map(|s| s.0).collect(),
                actions: with_actions.then(|| steps.iter().map(|s| s.1).collect()),
            })
            .collect();
        let mut json = serde_json::to_value(demos_to_json(trajectories)).unwrap();
        for (t, (steps, _, with_features)) in json["trajectories"].as_array_mut().unwrap().iter_mut().zip(&ts) {
            if *with_features {
                t["features"] = steps.iter().map(|s| s.2.clone()).collect::<Vec<_>>().into();
            }
        }
        serde_json::to_vec(&json).unwrap()
    })
}

// ---------------------------------------------------------------------------------
// .npz, written by hand so that the arrays can be malformed inside a valid zip

/// One `.npy` member: dtype descriptor, memory order, declared shape, raw data.
#[derive(Debug, Clone)]
struct Npy {
    name: String,
    descr: String,
    fortran: bool,
    shape: Vec<u64>,
    data: Vec<u8>,
}

impl Npy {
    fn f64(name: &str, shape: &[u64], values: &[f64]) -> Self {
        let data = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        Self { name: name.into(), descr: "<f8".into(), fortran: false, shape: shape.to_vec(), data }
    }

    fn bytes(&self) -> Vec<u8> {
        let shape = match self.shape.len() {
            1 => format!("({},)", self.shape[0]),
            _ => format!("({})", self.shape.iter().map(u64::to_string).collect::<Vec<_>>().join(", ")),
        };
        let fortran = if self.fortran { "True" } else { "False" };
        let mut header = format!("{{'descr': '{}', 'fortran_order': {fortran}, 'shape': {shape}, }}", self.descr);
        // Magic (6) + version (2) + length (2) + header, padded with spaces to 64 bytes, then '\n'.
        while (10 + header.len() + 1) % 64 != 0 {
            header.push(' ');
        }
        header.push('\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend((header.len() as u16).to_le_bytes());
        out.extend(header.as_bytes());
        out.extend(&self.data);
        out
    }
}

fn npz_bytes(arrays: &[Npy]) -> Vec<u8> {
    let mut npz = npyz::npz::NpzWriter::new(std::io::Cursor::new(Vec::new()));
    let zip = npz.zip_writer();
    for array in arrays {
        zip.start_file(format!("{}.npy", array.name), Default::default()).unwrap();
        zip.write_all(&array.bytes()).unwrap();
    }
    zip.finish().unwrap().into_inner()
}

/// The arrays of a valid `.npz` MDP (`P` as `[A, S, S]`).
fn npz_arrays(small: &Small) -> Vec<Npy> {
    let (mdp, phi) = (&small.mdp, &small.features);
    let (n, m, k) = (mdp.n_states(), mdp.n_actions(), phi.n_features());
    let mut p = vec![0.0; m * n * n];
    for a in 0..m {
        for s in 0..n {
            for t in 0..n {
                p[(a * n + s) * n + t] = mdp.probability(s, a, t);
            }
        }
    }
    let phi_values: Vec<f64> = (0..n).flat_map(|s| phi.to_dense(s, 0)).collect();
    let mut arrays = vec![
        Npy::f64("P", &[m as u64, n as u64, n as u64], &p),
        Npy::f64("phi", &[n as u64, k as u64], &phi_values),
        Npy::f64("initial", &[n as u64], mdp.initial()),
        Npy::f64("discount", &[], &[mdp.gamma()]),
    ];
    if let Some(w) = &small.weights {
        arrays.push(Npy::f64("reward_weights", &[k as u64], w));
    }
    arrays
}

/// A change to one array of an `.npz`.
#[derive(Debug, Clone)]
enum ArrayMutation {
    Descr(&'static str),
    Fortran,
    /// A new shape: rank 0 to 4, dimensions 0 to 20 or 2^15 (so that the element count
    /// stays below 2^60).
    Shape(Vec<u64>),
    /// Keep this many bytes of the data.
    Truncate(Index),
    /// Append bytes to the data.
    Extend(Vec<u8>),
    /// Overwrite one f64 of the data.
    Value(Index, f64),
    Remove,
    Rename(&'static str),
}

fn array_mutation() -> impl Strategy<Value = ArrayMutation> {
    let descr = prop::sample::select(vec![
        "<f8", ">f8", "<f4", "<i8", "<i4", "|b1", "|u1", "<u8", "<c16", "|O", "<U3", "bogus",
    ]);
    let dim = prop_oneof![4 => 0..=20u64, 1 => Just(1u64 << 15)];
    let value =
        prop::sample::select(vec![f64::NAN, f64::INFINITY, -f64::INFINITY, -1.0, 0.0, 1.0, 2.0, 1e-320, 1e300, 0.5]);
    prop_oneof![
        descr.prop_map(ArrayMutation::Descr),
        Just(ArrayMutation::Fortran),
        proptest::collection::vec(dim, 0..=4).prop_map(ArrayMutation::Shape),
        any::<Index>().prop_map(ArrayMutation::Truncate),
        proptest::collection::vec(any::<u8>(), 1..=16).prop_map(ArrayMutation::Extend),
        (any::<Index>(), value).prop_map(|(i, v)| ArrayMutation::Value(i, v)),
        Just(ArrayMutation::Remove),
        prop::sample::select(vec!["P", "phi", "initial", "discount", "reward_weights", "extra"])
            .prop_map(ArrayMutation::Rename),
    ]
}

fn mutate_arrays(arrays: &mut Vec<Npy>, mutations: &[(Index, ArrayMutation)]) {
    for (which, mutation) in mutations {
        if arrays.is_empty() {
            return;
        }
        let i = which.index(arrays.len());
        let array = &mut arrays[i];
        match mutation {
            ArrayMutation::Descr(d) => array.descr = (*d).into(),
            ArrayMutation::Fortran => array.fortran = !array.fortran,
            ArrayMutation::Shape(shape) => array.shape = shape.clone(),
            ArrayMutation::Truncate(at) => {
                let keep = at.index(array.data.len() + 1);
                array.data.truncate(keep);
            }
            ArrayMutation::Extend(bytes) => array.data.extend(bytes),
            ArrayMutation::Value(at, v) => {
                let count = array.data.len() / 8;
                if count > 0 {
                    let j = at.index(count) * 8;
                    array.data[j..j + 8].copy_from_slice(&v.to_le_bytes());
                }
            }
            ArrayMutation::Remove => {
                arrays.remove(i);
            }
            ArrayMutation::Rename(name) => array.name = (*name).into(),
        }
    }
}

// ---------------------------------------------------------------------------------
// Byte, token and JSON-value mutations

#[derive(Debug, Clone)]
enum ByteMutation {
    Flip(Index, u8),
    Delete(Index, usize),
    Insert(Index, Vec<u8>),
    Duplicate(Index, usize),
    Truncate(Index),
    /// Replace the `Index`-th number of the text by an edge case.
    Token(Index, &'static str),
}

/// Numbers (and non-numbers) that a token mutation writes. Integers stay at most
/// `MAX_COUNT` (see the module documentation).
const TOKENS: &[&str] = &[
    "-1",
    "0",
    "1",
    "2",
    "3",
    "12",
    "10000",
    "0.5",
    "1.5",
    "-0",
    "-0.0",
    "1e308",
    "1e309",
    "-1e309",
    "1e-320",
    "0.9999999999",
    "1.0000000001",
    "1.0",
    "NaN",
    "null",
    "true",
    "\"1\"",
    "[]",
    "{}",
    "[1]",
    "1e3",
];

#[test]
fn tokens_stay_below_the_known_allocation_crash() {
    for token in TOKENS {
        if let Ok(n) = token.parse::<u64>() {
            assert!(n <= MAX_COUNT, "{token}");
        }
    }
}

fn byte_mutation() -> impl Strategy<Value = ByteMutation> {
    prop_oneof![
        1 => (any::<Index>(), any::<u8>()).prop_map(|(i, b)| ByteMutation::Flip(i, b)),
        1 => (any::<Index>(), 1..=16usize).prop_map(|(i, n)| ByteMutation::Delete(i, n)),
        1 => (any::<Index>(), proptest::collection::vec(any::<u8>(), 1..=8)).prop_map(|(i, b)| ByteMutation::Insert(i, b)),
        1 => (any::<Index>(), 1..=32usize).prop_map(|(i, n)| ByteMutation::Duplicate(i, n)),
        1 => any::<Index>().prop_map(ByteMutation::Truncate),
        3 => (any::<Index>(), prop::sample::select(TOKENS)).prop_map(|(i, t)| ByteMutation::Token(i, t)),
    ]
}

/// Byte ranges of the numbers in `text`.
fn number_spans(text: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut i = 0;
    while i < text.len() {
        let starts = text[i].is_ascii_digit() || (text[i] == b'-' && text.get(i + 1).is_some_and(u8::is_ascii_digit));
        if starts {
            let start = i;
            i += 1;
            while i < text.len() && (text[i].is_ascii_digit() || b".eE+-".contains(&text[i])) {
                i += 1;
            }
            spans.push((start, i));
        } else {
            i += 1;
        }
    }
    spans
}

fn mutate_bytes(bytes: &mut Vec<u8>, mutations: &[ByteMutation]) {
    for mutation in mutations {
        let len = bytes.len();
        match mutation {
            ByteMutation::Flip(i, b) if len > 0 => {
                let i = i.index(len);
                bytes[i] ^= (*b).max(1);
            }
            ByteMutation::Delete(i, n) if len > 0 => {
                let i = i.index(len);
                bytes.drain(i..(i + n).min(len));
            }
            ByteMutation::Insert(i, b) => {
                let i = i.index(len + 1);
                bytes.splice(i..i, b.iter().copied());
            }
            ByteMutation::Duplicate(i, n) if len > 0 => {
                let i = i.index(len);
                let piece: Vec<u8> = bytes[i..(i + n).min(len)].to_vec();
                bytes.splice(i..i, piece);
            }
            ByteMutation::Truncate(i) => bytes.truncate(i.index(len + 1)),
            ByteMutation::Token(i, token) => {
                let spans = number_spans(bytes);
                if !spans.is_empty() {
                    let (start, end) = spans[i.index(spans.len())];
                    bytes.splice(start..end, token.bytes());
                }
            }
            _ => {}
        }
    }
}

#[derive(Debug, Clone)]
enum ValueMutation {
    Replace(Index, Value),
    Remove(Index),
    Duplicate(Index),
    AddField(Index, String),
}

fn json_leaf() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        (-3i64..=20).prop_map(Value::from),
        prop::sample::select(vec![-1.5, -0.0, 0.5, 0.999, 1.0 + 1e-9, 1e300, 2.5, f64::MIN_POSITIVE])
            .prop_map(Value::from),
        "[a-z]{0,3}".prop_map(Value::String),
        Just(Value::Array(vec![])),
        Just(serde_json::json!({})),
        proptest::collection::vec((0..5i64).prop_map(Value::from), 0..=5).prop_map(Value::Array),
    ]
}

fn value_mutation() -> impl Strategy<Value = ValueMutation> {
    prop_oneof![
        3 => (any::<Index>(), json_leaf()).prop_map(|(i, v)| ValueMutation::Replace(i, v)),
        1 => any::<Index>().prop_map(ValueMutation::Remove),
        1 => any::<Index>().prop_map(ValueMutation::Duplicate),
        1 => (any::<Index>(), prop::sample::select(vec!["states", "actions", "extra", "features", "a\nb", ""]))
            .prop_map(|(i, k)| ValueMutation::AddField(i, k.to_owned())),
    ]
}

/// The number of nodes of a JSON value (itself included).
fn count_nodes(v: &Value) -> usize {
    1 + match v {
        Value::Array(a) => a.iter().map(count_nodes).sum(),
        Value::Object(o) => o.values().map(count_nodes).sum(),
        _ => 0,
    }
}

/// Applies `mutation` to the `target`-th node in pre-order; `target` counts down.
fn mutate_node(v: &mut Value, target: &mut usize, mutation: &ValueMutation) -> bool {
    if *target == 0 {
        match mutation {
            ValueMutation::Replace(_, new) => *v = new.clone(),
            ValueMutation::AddField(_, key) => {
                if let Value::Object(o) = v {
                    o.insert(key.clone(), Value::from(1));
                }
            }
            // Remove and duplicate act on a child of this node.
            ValueMutation::Remove(i) => match v {
                Value::Array(a) if !a.is_empty() => {
                    a.remove(i.index(a.len()));
                }
                Value::Object(o) if !o.is_empty() => {
                    let key = o.keys().nth(i.index(o.len())).unwrap().clone();
                    o.remove(&key);
                }
                _ => {}
            },
            ValueMutation::Duplicate(i) => {
                if let Value::Array(a) = v
                    && !a.is_empty()
                {
                    let j = i.index(a.len());
                    let copy = a[j].clone();
                    a.insert(j, copy);
                }
            }
        }
        return true;
    }
    *target -= 1;
    match v {
        Value::Array(a) => a.iter_mut().any(|c| mutate_node(c, target, mutation)),
        Value::Object(o) => o.values_mut().any(|c| mutate_node(c, target, mutation)),
        _ => false,
    }
}

fn mutate_json(bytes: &[u8], mutations: &[ValueMutation]) -> Vec<u8> {
    let mut v: Value = serde_json::from_slice(bytes).expect("a valid file is json");
    for mutation in mutations {
        let at = match mutation {
            ValueMutation::Replace(i, _) | ValueMutation::Remove(i) | ValueMutation::Duplicate(i) => i,
            ValueMutation::AddField(i, _) => i,
        };
        let mut target = at.index(count_nodes(&v));
        mutate_node(&mut v, &mut target, mutation);
    }
    serde_json::to_vec(&v).unwrap()
}

// ---------------------------------------------------------------------------------
// The check

#[derive(Debug, Clone)]
enum Input {
    /// Arbitrary bytes, read under each name.
    Garbage(Vec<u8>),
    /// A valid JSON MDP, then value-level and byte-level mutations.
    Json(Small, Vec<ValueMutation>, Vec<ByteMutation>),
    /// A valid `.npz` MDP, then array-level and byte-level mutations.
    Npz(Small, Vec<(Index, ArrayMutation)>, Vec<ByteMutation>),
    /// Valid demonstrations for `Small`'s sizes, then mutations.
    Demos(Small, Vec<u8>, Vec<ValueMutation>, Vec<ByteMutation>),
    /// A valid weights file (`k` numbers), then mutations.
    Weights(Vec<f64>, Vec<ByteMutation>),
}

/// No mutation three times in four, else one (byte mutations of a zip archive mostly
/// stop at its checksums).
fn rarely<T: std::fmt::Debug + Clone>(s: impl Strategy<Value = T>) -> impl Strategy<Value = Vec<T>> {
    prop_oneof![3 => Just(Vec::new()), 1 => proptest::collection::vec(s, 1..=1)]
}

fn input() -> impl Strategy<Value = Input> {
    let few_bytes = || proptest::collection::vec(byte_mutation(), 0..=3);
    let few_values = || proptest::collection::vec(value_mutation(), 0..=3);
    prop_oneof![
        proptest::collection::vec(any::<u8>(), 0..=512).prop_map(Input::Garbage),
        (small_mdp(), few_values(), few_bytes()).prop_map(|(s, v, b)| Input::Json(s, v, b)),
        (small_mdp(), proptest::collection::vec((any::<Index>(), array_mutation()), 0..=3), rarely(byte_mutation()))
            .prop_map(|(s, a, b)| Input::Npz(s, a, b)),
        small_mdp()
            .prop_flat_map(move |s| {
                let (n, m, k) = (s.mdp.n_states(), s.mdp.n_actions(), s.features.n_features());
                (Just(s), demos(n, m, k), few_values(), few_bytes())
            })
            .prop_map(|(s, d, v, b)| Input::Demos(s, d, v, b)),
        (proptest::collection::vec(-1.0..=1.0f64, 1..=4), few_bytes()).prop_map(|(w, b)| Input::Weights(w, b)),
    ]
}

/// An error must name the file it is about.
fn check_error(path: &Path, e: &FormatError) -> Result<(), TestCaseError> {
    let message = e.to_string();
    prop_assert!(message.starts_with(&path.display().to_string()), "error does not name the file: {}", message);
    prop_assert!(message.len() > path.display().to_string().len() + 2, "empty error: {}", message);
    Ok(())
}

fn check_input(dir: &Path, input: &Input) -> Result<(), TestCaseError> {
    match input {
        Input::Garbage(bytes) => {
            for name in ["garbage.json", "garbage.npz", "garbage"] {
                let path = dir.join(name);
                std::fs::write(&path, bytes).unwrap();
                // Any reader, any sizes: no panic, and an error. (Arbitrary bytes are
                // never a valid MDP or demonstrations file; a short JSON text such as `[1]`
                // is a valid weights file.)
                let e = read_mdp(&path).err();
                prop_assert!(e.is_some(), "{} bytes read as an mdp", bytes.len());
                check_error(&path, &e.unwrap())?;
                for k in [1, 3] {
                    let e = read_demos(&path, 4, 2, k).err();
                    prop_assert!(e.is_some(), "{} bytes read as demonstrations", bytes.len());
                    check_error(&path, &e.unwrap())?;
                    match read_weights(&path, k) {
                        Err(e) => check_error(&path, &e)?,
                        Ok(_) => prop_assert!(serde_json::from_slice::<Value>(bytes).is_ok()),
                    }
                }
            }
        }
        Input::Json(small, values, bytes) => {
            let valid = mdp_json(small);
            let path = dir.join("mdp.json");
            std::fs::write(&path, &valid).unwrap();
            let read = read_mdp(&path).unwrap();
            prop_assert_eq!(read.mdp.n_states(), small.mdp.n_states());
            prop_assert_eq!(read.features.n_features(), small.features.n_features());
            for s in 0..small.mdp.n_states() {
                prop_assert_eq!(read.features.to_dense(s, 0), small.features.to_dense(s, 0));
            }
            let mut mutated = mutate_json(&valid, values);
            mutate_bytes(&mut mutated, bytes);
            std::fs::write(&path, &mutated).unwrap();
            if let Err(e) = read_mdp(&path) {
                check_error(&path, &e)?;
            }
            // The weights reader accepts an MDP file that has weights.
            if let Err(e) = read_weights(&path, small.features.n_features()) {
                check_error(&path, &e)?;
            }
        }
        Input::Npz(small, arrays, bytes) => {
            let mut members = npz_arrays(small);
            let path = dir.join("mdp.npz");
            std::fs::write(&path, npz_bytes(&members)).unwrap();
            let read = read_mdp(&path).unwrap();
            prop_assert_eq!(read.mdp.n_states(), small.mdp.n_states());
            prop_assert_eq!(read.mdp.n_actions(), small.mdp.n_actions());
            mutate_arrays(&mut members, arrays);
            let mut mutated = npz_bytes(&members);
            mutate_bytes(&mut mutated, bytes);
            std::fs::write(&path, &mutated).unwrap();
            if let Err(e) = read_mdp(&path) {
                check_error(&path, &e)?;
            }
        }
        Input::Demos(small, valid, values, bytes) => {
            let (n, m, k) = (small.mdp.n_states(), small.mdp.n_actions(), small.features.n_features());
            let path = dir.join("demos.json");
            std::fs::write(&path, valid).unwrap();
            let read = read_demos(&path, n, m, k).unwrap();
            prop_assert!(!read.is_empty());
            let mut mutated = mutate_json(valid, values);
            mutate_bytes(&mut mutated, bytes);
            std::fs::write(&path, &mutated).unwrap();
            if let Err(e) = read_demos(&path, n, m, k) {
                check_error(&path, &e)?;
            }
            // A demonstrations file is not an MDP file.
            prop_assert!(read_mdp(&path).is_err());
        }
        Input::Weights(w, bytes) => {
            let path = dir.join("weights.json");
            let valid = serde_json::to_vec(w).unwrap();
            std::fs::write(&path, &valid).unwrap();
            let read = read_weights(&path, w.len()).unwrap();
            prop_assert_eq!(&read, w);
            prop_assert!(read_weights(&path, w.len() + 1).is_err());
            let mut mutated = valid.clone();
            mutate_bytes(&mut mutated, bytes);
            std::fs::write(&path, &mutated).unwrap();
            if let Err(e) = read_weights(&path, w.len()) {
                check_error(&path, &e)?;
            }
        }
    }
    Ok(())
}

/// A scratch directory for one case, in memory (`/dev/shm`) where there is one: the
/// cases write tens of thousands of small files, which on a busy disk took 15 times as
/// long.
fn scratch() -> tempfile::TempDir {
    let shm = Path::new("/dev/shm");
    if shm.is_dir()
        && let Ok(dir) = tempfile::Builder::new().prefix("apprentice-loaders").tempdir_in(shm)
    {
        return dir;
    }
    tempfile::tempdir().expect("a temporary directory")
}

proptest! {
    #![proptest_config(config(LOADERS_CASES))]

    #[test]
    fn loaders(input in input()) {
        let dir = scratch();
        check_input(dir.path(), &input)?;
    }
}
