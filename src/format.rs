//! The input formats of the `apprentice` command (documented in `docs/formats.md`):
//! an MDP\R with features as JSON or `.npz`, reward weights, and demonstrations.
//!
//! Every loader returns a [`FormatError`] whose message is one line naming the problem
//! and where it is; none of them panics on any input.

use std::collections::BTreeMap;
use std::io::{self, Read, Seek};
use std::path::{Path, PathBuf};

use mdp_core::{Features, MdpError, TabularMdp, Trajectory, Transition};
use serde::{Deserialize, Serialize};

/// A problem with an input file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FormatError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: io::Error,
    },
    /// The file is not valid JSON of the expected shape.
    #[error("{path}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// serde's message, with line and column.
        message: String,
    },
    /// The file parses but its content is invalid.
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong, and where.
        message: String,
    },
}

impl FormatError {
    fn invalid(path: &Path, message: impl std::fmt::Display) -> Self {
        Self::Invalid { path: path.to_owned(), message: message.to_string() }
    }
}

/// `Result` with [`FormatError`].
pub type Result<T, E = FormatError> = std::result::Result<T, E>;

/// An MDP\R with its features and, optionally, true reward weights: what an MDP file
/// holds.
#[derive(Debug, Clone)]
pub struct MdpFile {
    /// The MDP\R.
    pub mdp: TabularMdp,
    /// The state features, one row per state.
    pub features: Features,
    /// The true weights `w*`, if the file has them.
    pub reward_weights: Option<Vec<f64>>,
}

/// The JSON MDP file, field by field (see `docs/formats.md`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MdpJson {
    /// Number of states.
    pub states: usize,
    /// Number of actions.
    pub actions: usize,
    /// Discount factor in `[0, 1)`.
    pub discount: f64,
    /// Initial distribution, one entry per state.
    pub initial: Vec<f64>,
    /// `[state, action, next_state, probability]` rows; repeated triples add up.
    pub transitions: Vec<[f64; 4]>,
    /// One row of `k` feature values in `[0, 1]` per state.
    pub features: Vec<Vec<f64>>,
    /// The true weights, `k` values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reward_weights: Option<Vec<f64>>,
}

/// Reads an MDP file: `.npz` by extension (or by its zip signature), JSON otherwise.
pub fn read_mdp(path: &Path) -> Result<MdpFile> {
    let bytes = std::fs::read(path).map_err(|source| FormatError::Io { path: path.to_owned(), source })?;
    if bytes.is_empty() {
        return Err(FormatError::invalid(path, "file is empty"));
    }
    let is_zip = bytes.starts_with(b"PK\x03\x04") || bytes.starts_with(b"PK\x05\x06");
    if is_zip || path.extension().is_some_and(|e| e.eq_ignore_ascii_case("npz")) {
        read_npz(path, io::Cursor::new(bytes))
    } else {
        let json: MdpJson = parse_json(path, &bytes)?;
        mdp_from_json(path, json)
    }
}

/// Parses JSON; a content error names the field it happened in (`actions: invalid
/// value ...`, `transitions[4][1]: ...`).
fn parse_json<'a, T: Deserialize<'a>>(path: &Path, bytes: &'a [u8]) -> Result<T> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let value = serde_path_to_error::deserialize(&mut de)
        .map_err(|e| FormatError::Json { path: path.to_owned(), message: json_message(&e) })?;
    de.end().map_err(|e| FormatError::Json { path: path.to_owned(), message: format!("invalid json ({e})") })?;
    Ok(value)
}

fn json_message(e: &serde_path_to_error::Error<serde_json::Error>) -> String {
    use serde_json::error::Category;
    let inner = e.inner();
    let at = e.path().to_string();
    match inner.classify() {
        Category::Eof => format!("truncated or empty json ({inner})"),
        Category::Syntax => format!("invalid json ({inner})"),
        Category::Data if at == "." => format!("unexpected content ({inner})"),
        Category::Data => format!("{at}: {inner}"),
        Category::Io => format!("read error ({inner})"),
    }
}

/// Converts a parsed JSON MDP file into the checked types.
pub fn mdp_from_json(path: &Path, json: MdpJson) -> Result<MdpFile> {
    let index = |row: usize, what: &str, x: f64| -> Result<usize> {
        if x.is_finite() && x >= 0.0 && x.fract() == 0.0 && x < u32::MAX as f64 {
            Ok(x as usize)
        } else {
            Err(FormatError::invalid(path, format!("transition row {row}: {what} {x} is not a non-negative integer")))
        }
    };
    let mut transitions = Vec::with_capacity(json.transitions.len());
    for (row, &[s, a, next, p]) in json.transitions.iter().enumerate() {
        transitions.push(Transition {
            state: index(row, "state", s)?,
            action: index(row, "action", a)?,
            next_state: index(row, "next state", next)?,
            probability: p,
        });
    }
    let mdp = TabularMdp::new(json.states, json.actions, json.discount, json.initial, transitions)
        .map_err(|e| FormatError::invalid(path, mdp_message(e)))?;
    if json.features.len() != json.states {
        return Err(FormatError::invalid(
            path,
            format!("features has {} rows, expected {} (one per state)", json.features.len(), json.states),
        ));
    }
    let features = Features::from_rows(&json.features).map_err(|e| FormatError::invalid(path, e))?;
    let reward_weights =
        json.reward_weights.map(|w| check_weights(path, "reward_weights", w, features.n_features())).transpose()?;
    Ok(MdpFile { mdp, features, reward_weights })
}

/// mdp-core's messages, with "transition i" spelled as the file's "transition row i".
fn mdp_message(e: MdpError) -> String {
    let message = e.to_string();
    match e {
        MdpError::TransitionIndex { .. } | MdpError::Probability { .. } => {
            message.replacen("transition ", "transition row ", 1)
        }
        _ => message,
    }
}

fn check_weights(path: &Path, what: &str, w: Vec<f64>, k: usize) -> Result<Vec<f64>> {
    if w.len() != k {
        return Err(FormatError::invalid(
            path,
            format!("{what} has {} values, expected {k} (one per feature)", w.len()),
        ));
    }
    if let Some(i) = w.iter().position(|x| !x.is_finite()) {
        return Err(FormatError::invalid(path, format!("{what} entry {i} is {}, expected a finite number", w[i])));
    }
    Ok(w)
}

/// Reads a weights file: a JSON array of `k` numbers, or an object with a
/// `reward_weights` array (so an MDP file can serve as its own weights file).
pub fn read_weights(path: &Path, k: usize) -> Result<Vec<f64>> {
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum WeightsJson {
        Array(Vec<f64>),
        Object { reward_weights: Vec<f64> },
    }
    let bytes = std::fs::read(path).map_err(|source| FormatError::Io { path: path.to_owned(), source })?;
    if bytes.is_empty() {
        return Err(FormatError::invalid(path, "file is empty"));
    }
    let _: serde_json::Value = parse_json(path, &bytes)?;
    let w = match serde_json::from_slice::<WeightsJson>(&bytes) {
        Ok(WeightsJson::Array(w) | WeightsJson::Object { reward_weights: w }) => w,
        Err(_) => {
            return Err(FormatError::invalid(
                path,
                "expected a json array of numbers or an object with a \"reward_weights\" array",
            ));
        }
    };
    check_weights(path, "weights", w, k)
}

// ---------------------------------------------------------------------------------
// .npz

fn read_npz<R: Read + Seek>(path: &Path, reader: R) -> Result<MdpFile> {
    let mut archive = npyz::npz::NpzArchive::new(reader)
        .map_err(|e| FormatError::invalid(path, format!("not a readable npz archive ({e})")))?;
    let (p_shape, p) = npz_array(path, &mut archive, "P")?.ok_or_else(|| missing(path, "P"))?;
    let (phi_shape, phi) = npz_array(path, &mut archive, "phi")?.ok_or_else(|| missing(path, "phi"))?;
    let (d_shape, initial) = npz_array(path, &mut archive, "initial")?.ok_or_else(|| missing(path, "initial"))?;
    let (g_shape, discount) = npz_array(path, &mut archive, "discount")?.ok_or_else(|| missing(path, "discount"))?;
    let weights = npz_array(path, &mut archive, "reward_weights")?;

    let [n_actions, n_states, n_states2] = p_shape[..] else {
        return Err(FormatError::invalid(
            path,
            format!("array P has shape {p_shape:?}, expected [actions, states, states]"),
        ));
    };
    if n_states != n_states2 {
        return Err(FormatError::invalid(
            path,
            format!("array P has shape {p_shape:?}, expected [actions, states, states]"),
        ));
    }
    let [phi_rows, k] = phi_shape[..] else {
        return Err(FormatError::invalid(
            path,
            format!("array phi has shape {phi_shape:?}, expected [states, features]"),
        ));
    };
    if d_shape.len() != 1 {
        return Err(FormatError::invalid(path, format!("array initial has shape {d_shape:?}, expected [states]")));
    }
    if discount.len() != 1 {
        return Err(FormatError::invalid(path, format!("array discount has shape {g_shape:?}, expected a scalar")));
    }
    let mut transitions = Vec::new();
    for a in 0..n_actions {
        for s in 0..n_states {
            for next in 0..n_states {
                let probability = p[(a * n_states + s) * n_states + next];
                if probability != 0.0 {
                    transitions.push(Transition { state: s, action: a, next_state: next, probability });
                }
            }
        }
    }
    let mdp = TabularMdp::new(n_states, n_actions, discount[0], initial, transitions).map_err(|e| match e {
        MdpError::Probability { state, action, next_state, probability, .. } => FormatError::invalid(
            path,
            format!("P[{action}, {state}, {next_state}] = {probability} is not a probability in [0, 1]"),
        ),
        e => FormatError::invalid(path, e),
    })?;
    if phi_rows != n_states {
        return Err(FormatError::invalid(
            path,
            format!("phi has {phi_rows} rows, expected {n_states} (one per state)"),
        ));
    }
    let features = Features::state(n_states, k, phi).map_err(|e| FormatError::invalid(path, e))?;
    let reward_weights = match weights {
        None => None,
        Some((shape, w)) if shape.len() == 1 => Some(check_weights(path, "reward_weights", w, k)?),
        Some((shape, _)) => {
            return Err(FormatError::invalid(
                path,
                format!("array reward_weights has shape {shape:?}, expected [features]"),
            ));
        }
    };
    Ok(MdpFile { mdp, features, reward_weights })
}

fn missing(path: &Path, name: &str) -> FormatError {
    FormatError::invalid(path, format!("npz archive has no array {name:?}"))
}

/// Reads one numeric array as `f64` in C order, with its shape.
fn npz_array<R: Read + Seek>(
    path: &Path,
    archive: &mut npyz::npz::NpzArchive<R>,
    name: &str,
) -> Result<Option<(Vec<usize>, Vec<f64>)>> {
    use npyz::{DType, Order, TypeChar};
    let bad = |e: &dyn std::fmt::Display| FormatError::invalid(path, format!("array {name}: {e}"));
    let Some(file) = archive.by_name(name).map_err(|e| bad(&e))? else {
        return Ok(None);
    };
    let shape: Vec<usize> = file.shape().iter().map(|&d| d as usize).collect();
    let order = file.order();
    let n = shape.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d)).unwrap_or(usize::MAX);
    if n > 1 << 34 {
        return Err(bad(&format!("shape {shape:?} is too large")));
    }
    let DType::Plain(ts) = file.dtype() else {
        return Err(bad(&"expected a plain numeric dtype"));
    };
    let values: Vec<f64> = match (ts.type_char(), ts.size_field()) {
        (TypeChar::Float, 8) => file.into_vec::<f64>().map_err(|e| bad(&e))?,
        (TypeChar::Float, 4) => file.into_vec::<f32>().map_err(|e| bad(&e))?.into_iter().map(f64::from).collect(),
        (TypeChar::Int, 8) => file.into_vec::<i64>().map_err(|e| bad(&e))?.into_iter().map(|x| x as f64).collect(),
        (TypeChar::Int, 4) => file.into_vec::<i32>().map_err(|e| bad(&e))?.into_iter().map(f64::from).collect(),
        (TypeChar::Bool, 1) => {
            file.into_vec::<bool>().map_err(|e| bad(&e))?.into_iter().map(|b| f64::from(u8::from(b))).collect()
        }
        _ => return Err(bad(&format!("dtype {ts} is not supported (use float64)"))),
    };
    if values.len() != n {
        return Err(bad(&format!("holds {} values for shape {shape:?}", values.len())));
    }
    let values = match order {
        Order::C => values,
        Order::Fortran => fortran_to_c(&shape, &values),
    };
    Ok(Some((shape, values)))
}

fn fortran_to_c(shape: &[usize], values: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; values.len()];
    let mut index = vec![0usize; shape.len()];
    for (f, &v) in values.iter().enumerate() {
        let mut rest = f;
        for (i, &d) in index.iter_mut().zip(shape) {
            *i = rest % d;
            rest /= d;
        }
        let c = index.iter().zip(shape).fold(0, |acc, (&i, &d)| acc * d + i);
        out[c] = v;
    }
    out
}

// ---------------------------------------------------------------------------------
// Writing

/// Writes an MDP file as JSON (the inverse of [`read_mdp`] for state features).
pub fn mdp_to_json(mdp: &TabularMdp, features: &Features, reward_weights: Option<&[f64]>) -> MdpJson {
    let mut transitions = Vec::new();
    for s in 0..mdp.n_states() {
        let block = mdp.block(s);
        for a in 0..mdp.n_actions() {
            for (&next, &p) in block.successors.iter().zip(block.row(a)) {
                if p != 0.0 {
                    transitions.push([s as f64, a as f64, f64::from(next), p]);
                }
            }
        }
    }
    MdpJson {
        states: mdp.n_states(),
        actions: mdp.n_actions(),
        discount: mdp.gamma(),
        initial: mdp.initial().to_vec(),
        transitions,
        features: (0..mdp.n_states()).map(|s| features.phi(s, 0).to_vec()).collect(),
        reward_weights: reward_weights.map(<[f64]>::to_vec),
    }
}

/// Serialises an [`MdpJson`] compactly, indices as integers.
pub fn mdp_json_bytes(json: &MdpJson) -> Vec<u8> {
    use std::fmt::Write;
    let mut out = String::with_capacity(64 + json.transitions.len() * 24 + json.features.len() * 8);
    let num = |x: f64| serde_json::to_string(&x).expect("finite");
    let list = |xs: &[f64]| format!("[{}]", xs.iter().map(|&x| compact(x)).collect::<Vec<_>>().join(","));
    write!(out, "{{\"states\":{},\"actions\":{},\"discount\":{},", json.states, json.actions, num(json.discount))
        .expect("string");
    write!(out, "\"initial\":{},\n\"transitions\":[", list(&json.initial)).expect("string");
    for (i, &[s, a, next, p]) in json.transitions.iter().enumerate() {
        let sep = if i == 0 { "\n" } else { ",\n" };
        write!(out, "{sep}[{},{},{},{}]", s as u64, a as u64, next as u64, num(p)).expect("string");
    }
    out.push_str("],\n\"features\":[");
    for (i, row) in json.features.iter().enumerate() {
        let sep = if i == 0 { "\n" } else { ",\n" };
        write!(out, "{sep}{}", list(row)).expect("string");
    }
    out.push(']');
    if let Some(w) = &json.reward_weights {
        write!(out, ",\n\"reward_weights\":{}", list(w)).expect("string");
    }
    out.push_str("}\n");
    out.into_bytes()
}

/// Shortest round-trip decimal, with integers written without a fraction.
fn compact(x: f64) -> String {
    if x.fract() == 0.0 && x.abs() < 1e15 {
        format!("{}", x as i64)
    } else {
        serde_json::to_string(&x).expect("finite")
    }
}

// ---------------------------------------------------------------------------------
// Demonstrations

/// The demonstrations file: `{"trajectories": [{"states": [..], "actions": [..]}, ..]}`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemosJson {
    /// The trajectories.
    pub trajectories: Vec<TrajectoryJson>,
}

/// One trajectory of a demonstrations file; extra fields (such as per-step features)
/// are kept but not read.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrajectoryJson {
    /// Visited states.
    pub states: Vec<usize>,
    /// Actions taken, one per state (optional).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actions: Option<Vec<usize>>,
    /// Anything else a producer recorded.
    #[serde(flatten)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// Reads and checks demonstrations against an MDP's sizes. A trajectory may carry
/// per-step feature vectors under `features` (as `apprentice highway drive` records);
/// when present, each must have `n_features` entries.
pub fn read_demos(path: &Path, n_states: usize, n_actions: usize, n_features: usize) -> Result<Vec<Trajectory>> {
    let bytes = std::fs::read(path).map_err(|source| FormatError::Io { path: path.to_owned(), source })?;
    if bytes.is_empty() {
        return Err(FormatError::invalid(path, "file is empty"));
    }
    let demos: DemosJson = parse_json(path, &bytes)?;
    if demos.trajectories.is_empty() {
        return Err(FormatError::invalid(path, "demonstrations hold no trajectory"));
    }
    for (i, t) in demos.trajectories.iter().enumerate() {
        let rows = t.extra.get("features").and_then(serde_json::Value::as_array).map_or(&[][..], Vec::as_slice);
        if let Some((step, row)) = rows.iter().enumerate().find(|(_, r)| r.as_array().map(Vec::len) != Some(n_features))
        {
            let got = row.as_array().map_or_else(|| "not an array".to_owned(), |r| format!("{} values", r.len()));
            return Err(FormatError::invalid(
                path,
                format!("trajectory {i}, step {step}: features has {got}, expected {n_features} (the mdp's k)"),
            ));
        }
    }
    let trajectories: Vec<Trajectory> =
        demos.trajectories.into_iter().map(|t| Trajectory { states: t.states, actions: t.actions }).collect();
    for (i, t) in trajectories.iter().enumerate() {
        t.validate(i, n_states, n_actions).map_err(|e| FormatError::invalid(path, e))?;
    }
    Ok(trajectories)
}

/// Writes trajectories as a demonstrations file.
pub fn demos_to_json(trajectories: &[Trajectory]) -> DemosJson {
    DemosJson {
        trajectories: trajectories
            .iter()
            .map(|t| TrajectoryJson { states: t.states.clone(), actions: t.actions.clone(), extra: BTreeMap::new() })
            .collect(),
    }
}
