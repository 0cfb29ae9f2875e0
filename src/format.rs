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
#[serde(deny_unknown_fields, expecting = "an mdp object (docs/formats.md)")]
pub struct MdpJson {
    /// Number of states.
    #[serde(deserialize_with = "integer")]
    pub states: usize,
    /// Number of actions.
    #[serde(deserialize_with = "integer")]
    pub actions: usize,
    /// Discount factor in `[0, MAX_DISCOUNT]`.
    pub discount: f64,
    /// Initial distribution, one entry per state.
    pub initial: Vec<f64>,
    /// `[state, action, next_state, probability]` rows; repeated triples add up.
    #[serde(deserialize_with = "transition_rows")]
    pub transitions: Vec<[f64; 4]>,
    /// The state features: dense rows or the sparse form.
    pub features: FeaturesJson,
    /// The true weights, `k` values.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "present")]
    pub reward_weights: Option<Vec<f64>>,
}

/// An optional field that, when present, must hold a value: `null` is refused like any
/// other value of the wrong type (the schema of docs/formats.md says `array`), not
/// read as the field's absence.
fn present<'de, D: serde::Deserializer<'de>, T: Deserialize<'de>>(
    deserializer: D,
) -> std::result::Result<Option<T>, D::Error> {
    T::deserialize(deserializer).map(Some)
}

/// A count or an index: a non-negative integer, written `3` or `3.0` (JSON Schema's
/// `integer`, which the schema of docs/formats.md uses, takes both).
struct Integer(usize);

impl<'de> Deserialize<'de> for Integer {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        use serde::de::{Error, Unexpected};
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = Integer;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a non-negative integer")
            }
            fn visit_u64<E: Error>(self, v: u64) -> std::result::Result<Integer, E> {
                usize::try_from(v).map(Integer).map_err(|_| E::invalid_value(Unexpected::Unsigned(v), &self))
            }
            fn visit_i64<E: Error>(self, v: i64) -> std::result::Result<Integer, E> {
                usize::try_from(v).map(Integer).map_err(|_| E::invalid_value(Unexpected::Signed(v), &self))
            }
            fn visit_f64<E: Error>(self, v: f64) -> std::result::Result<Integer, E> {
                // Integral and exact in f64 (below 2^53).
                if v.fract() == 0.0 && (0.0..9_007_199_254_740_992.0).contains(&v) {
                    Ok(Integer(v as usize))
                } else if v.fract() == 0.0 && v > 0.0 {
                    // An integer beyond u64 reaches here as a float (serde_json reads
                    // `1e32` and `100000000000000000000000000000000` alike).
                    Err(E::custom(format_args!("{v:e} is too large for a count or an index")))
                } else {
                    Err(E::invalid_value(Unexpected::Float(v), &self))
                }
            }
        }
        deserializer.deserialize_any(Visitor)
    }
}

fn integer<'de, D: serde::Deserializer<'de>>(deserializer: D) -> std::result::Result<usize, D::Error> {
    Integer::deserialize(deserializer).map(|i| i.0)
}

fn integers<'de, D: serde::Deserializer<'de>>(deserializer: D) -> std::result::Result<Vec<usize>, D::Error> {
    Vec::<Integer>::deserialize(deserializer).map(|v| v.into_iter().map(|i| i.0).collect())
}

/// An optional list; `null` is absent, as serde's `Option` reads it.
fn optional_integers<'de, D: serde::Deserializer<'de>>(
    deserializer: D,
) -> std::result::Result<Option<Vec<usize>>, D::Error> {
    Option::<Vec<Integer>>::deserialize(deserializer).map(|v| v.map(|v| v.into_iter().map(|i| i.0).collect()))
}

/// One `[state, action, next_state, probability]` row; a row of another length is
/// named as such (serde's arrays report a fifth entry as "trailing characters").
struct TransitionRow([f64; 4]);

impl<'de> Deserialize<'de> for TransitionRow {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        use serde::de::SeqAccess;
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = TransitionRow;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a transition row [state, action, next_state, probability]")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> std::result::Result<TransitionRow, A::Error> {
                exactly(seq, &self).map(TransitionRow)
            }
        }
        deserializer.deserialize_seq(Visitor)
    }
}

/// Exactly `N` numbers from `seq`; a list of another length is `invalid_length` with
/// its whole length (serde's arrays stop at the first extra entry, "trailing
/// characters").
fn exactly<'de, A: serde::de::SeqAccess<'de>, const N: usize>(
    mut seq: A,
    expected: &dyn serde::de::Expected,
) -> std::result::Result<[f64; N], A::Error> {
    use serde::de::{Error, IgnoredAny};
    let mut row = [0.0; N];
    for (i, x) in row.iter_mut().enumerate() {
        *x = seq.next_element()?.ok_or_else(|| A::Error::invalid_length(i, expected))?;
    }
    let mut len = N;
    while seq.next_element::<IgnoredAny>()?.is_some() {
        len += 1;
    }
    if len > N {
        return Err(A::Error::invalid_length(len, expected));
    }
    Ok(row)
}

fn transition_rows<'de, D: serde::Deserializer<'de>>(deserializer: D) -> std::result::Result<Vec<[f64; 4]>, D::Error> {
    // The same layout: the collect reuses the vector.
    Vec::<TransitionRow>::deserialize(deserializer).map(|rows| rows.into_iter().map(|row| row.0).collect())
}

/// The `features` field of a JSON MDP file: one row of `k` values per state, or the
/// sparse form `{"n_features": k, "rows": [[[index, value], ...], ...]}`.
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum FeaturesJson {
    /// One row of `k` feature values in `[0, 1]` per state.
    Dense(Vec<Vec<f64>>),
    /// The non-zero features of each state.
    Sparse(SparseFeaturesJson),
}

/// The sparse form of the `features` field.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, expecting = "an object {\"n_features\": k, \"rows\": [...]}")]
pub struct SparseFeaturesJson {
    /// The dimension `k`.
    #[serde(deserialize_with = "integer")]
    pub n_features: usize,
    /// One list of `[feature index, value]` pairs per state; unlisted features are 0.
    pub rows: Vec<Vec<FeaturePair>>,
}

/// One `[index, value]` pair of the sparse form. The index is read as a number, so
/// that a non-integer gets an error naming its state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeaturePair {
    /// The feature index, an integer in `0..k`.
    pub index: f64,
    /// The feature value, in `[0, 1]`.
    pub value: f64,
}

impl Serialize for FeaturePair {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        [self.index, self.value].serialize(serializer)
    }
}

/// A list of exactly two numbers; another length is an error at its path
/// (`features.rows[3][0]: invalid length 3, expected ...`).
impl<'de> Deserialize<'de> for FeaturePair {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        struct Pair;
        impl<'de> serde::de::Visitor<'de> for Pair {
            type Value = FeaturePair;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a pair [feature index, value]")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, seq: A) -> std::result::Result<FeaturePair, A::Error> {
                exactly(seq, &self).map(|[index, value]| FeaturePair { index, value })
            }
        }
        deserializer.deserialize_seq(Pair)
    }
}

/// A JSON array is the dense form, an object the sparse form; errors keep their path
/// (`features[3][1]`, `features.rows[2][0]`).
impl<'de> Deserialize<'de> for FeaturesJson {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        use serde::de::value::{MapAccessDeserializer, SeqAccessDeserializer};
        struct Form;
        impl<'de> serde::de::Visitor<'de> for Form {
            type Value = FeaturesJson;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a list of feature rows or an object {\"n_features\": k, \"rows\": [...]}")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, seq: A) -> std::result::Result<FeaturesJson, A::Error> {
                Vec::deserialize(SeqAccessDeserializer::new(seq)).map(FeaturesJson::Dense)
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> std::result::Result<FeaturesJson, A::Error> {
                SparseFeaturesJson::deserialize(MapAccessDeserializer::new(map)).map(FeaturesJson::Sparse)
            }
        }
        deserializer.deserialize_any(Form)
    }
}

/// An `.npz` file, by its name or its zip signature.
fn is_npz(path: &Path, bytes: &[u8]) -> bool {
    let is_zip = bytes.starts_with(b"PK\x03\x04") || bytes.starts_with(b"PK\x05\x06");
    is_zip || path.extension().is_some_and(|e| e.eq_ignore_ascii_case("npz"))
}

/// The largest discount the tool accepts, `1 - 1e-8`. Round-off in the planners and
/// the evaluators grows as `1 / (1 - gamma)`: on a 3-state MDP `solve` matched exact
/// rational arithmetic to 2.7e-9 relative at `1 - 1e-8`, to 3.9e-5 at `1 - 1e-12`,
/// and at `1 - 1e-15` value iteration could not certify an answer at all.
pub const MAX_DISCOUNT: f64 = 1.0 - 1e-8;

/// Refuses a discount in `(MAX_DISCOUNT, 1)`, naming `what` (the field or the flag);
/// others are left to the MDP's own check.
pub fn check_discount(what: &str, gamma: f64) -> std::result::Result<(), String> {
    if gamma > MAX_DISCOUNT && gamma < 1.0 {
        return Err(format!(
            "{what} {} is too close to 1: at most 1 - 1e-8 = {} is accepted (the planners' round-off grows \
             as 1 / (1 - discount), and beyond that their answers are not reliable)",
            shown(gamma),
            shown(MAX_DISCOUNT)
        ));
    }
    Ok(())
}

/// Reads an MDP file: `.npz` by extension (or by its zip signature), JSON otherwise.
pub fn read_mdp(path: &Path) -> Result<MdpFile> {
    let bytes = std::fs::read(path).map_err(|source| FormatError::Io { path: path.to_owned(), source })?;
    if bytes.is_empty() {
        return Err(FormatError::invalid(path, "file is empty"));
    }
    if is_npz(path, &bytes) {
        read_npz(path, io::Cursor::new(bytes))
    } else {
        require_object(path, &bytes)?;
        let json: MdpJson = parse_json(path, &bytes)?;
        drop(bytes); // the file's text is not needed any more (hundreds of MB at scale)
        mdp_from_json(path, json)
    }
}

/// The files' top level is an object with named fields. Refused here because serde
/// would also read a struct from an array of its fields in order (`[3, 2, 0.9, ...]`),
/// which the format does not allow.
fn require_object(path: &Path, bytes: &[u8]) -> Result<()> {
    match bytes.iter().find(|b| !b.is_ascii_whitespace()) {
        Some(b'[') => Err(FormatError::invalid(
            path,
            "expected a json object with named fields (docs/formats.md), found an array",
        )),
        _ => Ok(()),
    }
}

/// Parses JSON; a content error names the field it happened in (`actions: invalid
/// value ...`, `transitions[4][1]: ...`).
///
/// A valid file is parsed once without tracking paths; only a file that fails is parsed
/// again with `serde_path_to_error`, for the message. The tracking cost about a fifth
/// of the load of the 1024 x 1024 gridworld's 504 MB file (7.0-7.8 s against 5.5-6.0 s
/// for reading and building the MDP, measured on a busy machine).
fn parse_json<'a, T: Deserialize<'a>>(path: &Path, bytes: &'a [u8]) -> Result<T> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    if let Ok(value) = T::deserialize(&mut de)
        && de.end().is_ok()
    {
        return Ok(value);
    }
    if bytes.starts_with(b"\xEF\xBB\xBF") {
        return Err(FormatError::invalid(
            path,
            "starts with a UTF-8 byte order mark, which a JSON file must not (RFC 8259); save it without one",
        ));
    }
    if bytes.starts_with(b"\x93NUMPY") {
        return Err(FormatError::invalid(
            path,
            "is a numpy .npy array, not JSON; the numpy form is an .npz archive of named arrays (np.savez, \
             docs/formats.md)",
        ));
    }
    // What Windows PowerShell's `>` writes: UTF-16 with its byte order mark.
    if bytes.starts_with(b"\xFF\xFE") || bytes.starts_with(b"\xFE\xFF") {
        return Err(FormatError::invalid(
            path,
            "is UTF-16 text (it starts with a UTF-16 byte order mark); a JSON file must be UTF-8 (RFC 8259): \
             save it as UTF-8",
        ));
    }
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

/// A finite, non-negative, integral number.
fn is_integer(x: f64) -> bool {
    x.is_finite() && x >= 0.0 && x.fract() == 0.0
}

/// `x` for a message, as the libraries' messages write it ([`mdp_core::shown`]).
pub use mdp_core::shown;

/// Converts a parsed JSON MDP file into the checked types.
pub fn mdp_from_json(path: &Path, json: MdpJson) -> Result<MdpFile> {
    // Before the indices, whose messages name the count.
    if json.states > u32::MAX as usize {
        let e = MdpError::TooManyStates { n_states: json.states, max: u32::MAX as usize };
        return Err(FormatError::invalid(path, mdp_message(e)));
    }
    for (row, &[s, a, next, _]) in json.transitions.iter().enumerate() {
        for (what, x, count) in
            [("state", s, json.states), ("action", a, json.actions), ("next state", next, json.states)]
        {
            if !is_integer(x) {
                return Err(FormatError::invalid(
                    path,
                    format!("transition row {row}: {what} {} is not a non-negative integer", shown(x)),
                ));
            }
            // Larger indices are out of range of any MDP this reads (it counts in u32);
            // the smaller ones `TabularMdp::new` checks against the counts.
            if x >= u32::MAX as f64 {
                return Err(FormatError::invalid(
                    path,
                    format!("transition row {row}: {what} {} is out of range (there are {count})", shown(x)),
                ));
            }
        }
    }
    // Converted lazily: a copy of the whole list would double its memory at scale.
    let transitions = json.transitions.into_iter().map(|[s, a, next, p]| Transition {
        state: s as usize,
        action: a as usize,
        next_state: next as usize,
        probability: p,
    });
    check_discount("discount", json.discount).map_err(|why| FormatError::invalid(path, why))?;
    let mdp = TabularMdp::new(json.states, json.actions, json.discount, json.initial, transitions)
        .map_err(|e| FormatError::invalid(path, mdp_message(e)))?;
    let n_rows = match &json.features {
        FeaturesJson::Dense(rows) => rows.len(),
        FeaturesJson::Sparse(sparse) => sparse.rows.len(),
    };
    if n_rows != json.states {
        return Err(FormatError::invalid(
            path,
            format!("features has {n_rows} rows, expected {} (one per state)", json.states),
        ));
    }
    let features = match &json.features {
        FeaturesJson::Dense(rows) if rows.first().is_some_and(Vec::is_empty) => {
            return Err(FormatError::invalid(path, "features[0] is empty, expected at least one feature per state"));
        }
        FeaturesJson::Dense(rows) => features_from_rows(rows),
        FeaturesJson::Sparse(sparse) => {
            if sparse.n_features == 0 {
                return Err(FormatError::invalid(path, "features.n_features is 0, expected at least 1"));
            }
            check_sparse_indices(path, sparse)?;
            let rows = sparse.rows.iter().map(|row| row.iter().map(|pair| (pair.index as usize, pair.value)));
            Features::sparse_state(json.states, sparse.n_features, rows)
        }
    }
    .map_err(|e| FormatError::invalid(path, e))?;
    let reward_weights =
        json.reward_weights.map(|w| check_weights(path, "reward_weights", w, features.n_features())).transpose()?;
    Ok(MdpFile { mdp, features, reward_weights })
}

/// Dense feature rows of which at most this share of the entries are not zero are kept
/// sparsely, as if the file had given them in the sparse form.
const SPARSE_MAX_DENSITY: f64 = 0.25;

/// `features` stored sparsely if at most [`SPARSE_MAX_DENSITY`] of their entries are not
/// zero. The numbers are the same to the bit (both storages sum by increasing feature
/// index from +0, and a zero entry adds +0 or -0, which changes no such sum); the work
/// of each reward `w . phi` and of each `mu` from a visitation drops from `O(S k)` to
/// `O(non-zeros)`: on the paper's gridworld (one of 64 features per state) about 1.1 ms
/// per IRL iteration at 128 x 128 (docs/performance-log.md).
fn sparse_if_mostly_zero(features: Features) -> Result<Features, MdpError> {
    let (n, k) = (features.n_states(), features.n_features());
    let nonzero: usize = (0..n).map(|s| features.row(s, 0).iter().count()).sum();
    if !mostly_zero(nonzero, n * k) {
        return Ok(features);
    }
    Features::sparse_state(n, k, (0..n).map(|s| features.row(s, 0).iter().collect::<Vec<_>>()))
}

/// Whether `nonzero` non-zero entries of `entries` make at most [`SPARSE_MAX_DENSITY`].
fn mostly_zero(nonzero: usize, entries: usize) -> bool {
    nonzero as f64 <= SPARSE_MAX_DENSITY * entries as f64
}

/// A file's dense rows as [`Features`], kept as [`sparse_if_mostly_zero`] keeps them, to
/// the bit; mostly-zero rows go straight into the sparse storage, without the dense
/// copy in between (8.4 MB at 128 x 128, 2 GB for dense rows at 512 x 512). Rows of
/// unequal lengths, and values that the sparse storage refuses, take the dense path,
/// whose error says what is wrong as it always did.
fn features_from_rows(rows: &[Vec<f64>]) -> Result<Features, MdpError> {
    let k = rows.first().map_or(0, Vec::len);
    if rows.iter().all(|row| row.len() == k) {
        let nonzero: usize = rows.iter().map(|row| row.iter().filter(|v| **v != 0.0).count()).sum();
        if mostly_zero(nonzero, rows.len() * k) {
            let entries =
                rows.iter().map(|row| row.iter().enumerate().filter(|(_, v)| **v != 0.0).map(|(j, &v)| (j, v)));
            if let Ok(features) = Features::sparse_state(rows.len(), k, entries) {
                return Ok(features);
            }
        }
    }
    Features::from_rows(rows).and_then(sparse_if_mostly_zero)
}

/// Every index of the sparse form is an integer below `k` (the rest is checked by
/// [`Features::sparse_state`]).
fn check_sparse_indices(path: &Path, sparse: &SparseFeaturesJson) -> Result<()> {
    let k = sparse.n_features;
    for (state, row) in sparse.rows.iter().enumerate() {
        for &FeaturePair { index, .. } in row {
            if !is_integer(index) {
                return Err(FormatError::invalid(
                    path,
                    format!("feature index {} of state {state} is not a non-negative integer", shown(index)),
                ));
            }
            if index >= k as f64 {
                return Err(FormatError::invalid(
                    path,
                    format!("feature {} of state {state} is out of range (there are {k} features)", shown(index)),
                ));
            }
        }
    }
    Ok(())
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
/// `reward_weights` array (so an MDP file can serve as its own weights file), or an
/// `.npz` MDP file with a `reward_weights` array.
pub fn read_weights(path: &Path, k: usize) -> Result<Vec<f64>> {
    /// Other fields are allowed: an MDP file serves as its own weights file.
    #[derive(Deserialize)]
    struct WeightsObject {
        reward_weights: Vec<f64>,
    }
    let bytes = std::fs::read(path).map_err(|source| FormatError::Io { path: path.to_owned(), source })?;
    if bytes.is_empty() {
        return Err(FormatError::invalid(path, "file is empty"));
    }
    if is_npz(path, &bytes) {
        let w = read_npz(path, io::Cursor::new(bytes))?
            .reward_weights
            .ok_or_else(|| FormatError::invalid(path, "no reward_weights array in this npz file"))?;
        return check_weights(path, "reward_weights", w, k);
    }
    // Parsed by its form, so that an error names its entry or field.
    match bytes.iter().find(|b| !b.is_ascii_whitespace()) {
        Some(b'[') => check_weights(path, "weights", parse_json::<Vec<f64>>(path, &bytes)?, k),
        Some(b'{') => check_weights(path, "weights", parse_json::<WeightsObject>(path, &bytes)?.reward_weights, k),
        _ => {
            // Not JSON at all gets the parser's message; other JSON, the format's.
            let _: serde_json::Value = parse_json(path, &bytes)?;
            Err(FormatError::invalid(
                path,
                "expected a json array of numbers or an object with a \"reward_weights\" array",
            ))
        }
    }
}

// ---------------------------------------------------------------------------------
// .npz

fn read_npz<R: Read + Seek>(path: &Path, reader: R) -> Result<MdpFile> {
    let mut archive = npyz::npz::NpzArchive::new(reader)
        .map_err(|e| FormatError::invalid(path, format!("not a readable npz archive ({e})")))?;
    // As the JSON form refuses unknown fields, a misspelt array is an error, not ignored.
    const ARRAYS: [&str; 5] = ["P", "phi", "initial", "discount", "reward_weights"];
    if let Some(unknown) = archive.array_names().find(|name| !ARRAYS.contains(name)) {
        return Err(FormatError::invalid(
            path,
            format!("unknown array `{unknown}`, expected {}", ARRAYS.map(|a| format!("`{a}`")).join(", ")),
        ));
    }
    // Two entries of one name: the zip reader keeps the last one silently; refused, as
    // the JSON form refuses a duplicate key.
    let zip = archive.zip_archive();
    if zip.len() != zip.file_names().count() {
        let mut seen = std::collections::HashSet::new();
        let duplicate = (0..zip.len()).find_map(|i| {
            zip.by_index_raw(i).ok().map(|f| f.name().to_owned()).filter(|name| !seen.insert(name.clone()))
        });
        return Err(FormatError::invalid(
            path,
            format!("two entries are named {:?}, expected each array once", duplicate.unwrap_or_default()),
        ));
    }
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
    check_discount("discount", discount[0]).map_err(|why| FormatError::invalid(path, why))?;
    let mdp = TabularMdp::new(n_states, n_actions, discount[0], initial, transitions).map_err(|e| match e {
        MdpError::Probability { state, action, next_state, probability, .. } => FormatError::invalid(
            path,
            format!("P[{action}, {state}, {next_state}] = {probability} is not a probability in [0, 1]"),
        ),
        // Zero probabilities are not passed on, so an all-zero row arrives as missing.
        MdpError::MissingRow { state, action } => {
            FormatError::invalid(path, format!("row P[{action}, {state}, :] sums to 0, expected 1"))
        }
        e => FormatError::invalid(path, e),
    })?;
    if phi_rows != n_states {
        return Err(FormatError::invalid(
            path,
            format!("phi has {phi_rows} rows, expected {n_states} (one per state)"),
        ));
    }
    let features =
        Features::state(n_states, k, phi).and_then(sparse_if_mostly_zero).map_err(|e| FormatError::invalid(path, e))?;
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
    // The header parser's errors run over several lines of its grammar, and the zip
    // reader's (compression, corrupt data) come the same way: the first line says it.
    let first_line = |e: &dyn std::fmt::Display| {
        let text = e.to_string();
        bad(&text.lines().next().unwrap_or("").trim())
    };
    let Some(file) = archive.by_name(name).map_err(|e| first_line(&e))? else {
        return Ok(None);
    };
    let shape: Vec<usize> = file.shape().iter().map(|&d| d as usize).collect();
    let order = file.order();
    let n = shape.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d)).unwrap_or(usize::MAX);
    if n > 1 << 34 {
        return Err(bad(&format!("shape {shape:?} is too large")));
    }
    // A compressed archive can claim gigabytes in a few: refused from its header,
    // before any of it is read, if its float64 values alone would not fit.
    if let Some(memory) = crate::memory::available()
        && 8.0 * n as f64 > memory
    {
        return Err(bad(&format!(
            "shape {shape:?} needs {:.1} GB as float64, more than the {:.1} GB of memory this process may use",
            8.0 * n as f64 / 1e9,
            memory / 1e9
        )));
    }
    let DType::Plain(ts) = file.dtype() else {
        return Err(bad(&"expected a plain numeric dtype"));
    };
    let read = |e: std::io::Error| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => bad(&format!("holds fewer values than its shape {shape:?} needs")),
        _ => bad(&e),
    };
    let values: Vec<f64> = match (ts.type_char(), ts.size_field()) {
        (TypeChar::Float, 8) => file.into_vec::<f64>().map_err(read)?,
        (TypeChar::Float, 4) => file.into_vec::<f32>().map_err(read)?.into_iter().map(f64::from).collect(),
        (TypeChar::Int, 8) => file.into_vec::<i64>().map_err(read)?.into_iter().map(|x| x as f64).collect(),
        (TypeChar::Int, 4) => file.into_vec::<i32>().map_err(read)?.into_iter().map(f64::from).collect(),
        (TypeChar::Bool, 1) => {
            file.into_vec::<bool>().map_err(read)?.into_iter().map(|b| f64::from(u8::from(b))).collect()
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

/// At most this many feature values (`S k`) are written in the dense form by
/// `apprentice gridworld`; larger maps need the sparse form.
pub const DENSE_FEATURES_MAX: usize = 1 << 26;

/// Writes an MDP file as JSON with dense feature rows (the inverse of [`read_mdp`] for
/// state features). It allocates `S k` numbers: see [`mdp_to_json_sparse`].
pub fn mdp_to_json(mdp: &TabularMdp, features: &Features, reward_weights: Option<&[f64]>) -> MdpJson {
    let rows = (0..mdp.n_states()).map(|s| features.to_dense(s, 0)).collect();
    mdp_json_with(mdp, FeaturesJson::Dense(rows), reward_weights)
}

/// Writes an MDP file as JSON with the sparse form of the features (the non-zeros of
/// each state), whatever the storage of `features`.
pub fn mdp_to_json_sparse(mdp: &TabularMdp, features: &Features, reward_weights: Option<&[f64]>) -> MdpJson {
    let rows = (0..mdp.n_states())
        .map(|s| features.row(s, 0).iter().map(|(index, value)| FeaturePair { index: index as f64, value }).collect())
        .collect();
    let sparse = SparseFeaturesJson { n_features: features.n_features(), rows };
    mdp_json_with(mdp, FeaturesJson::Sparse(sparse), reward_weights)
}

fn mdp_json_with(mdp: &TabularMdp, features: FeaturesJson, reward_weights: Option<&[f64]>) -> MdpJson {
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
        features,
        reward_weights: reward_weights.map(<[f64]>::to_vec),
    }
}

/// Serialises an [`MdpJson`] compactly, indices as integers.
pub fn mdp_json_bytes(json: &MdpJson) -> Vec<u8> {
    use std::fmt::Write;
    let mut out = String::with_capacity(64 + json.transitions.len() * 24 + json.initial.len() * 16);
    let num = |x: f64| serde_json::to_string(&x).expect("finite");
    let list = |xs: &[f64]| format!("[{}]", xs.iter().map(|&x| compact(x)).collect::<Vec<_>>().join(","));
    write!(out, "{{\"states\":{},\"actions\":{},\"discount\":{},", json.states, json.actions, num(json.discount))
        .expect("string");
    write!(out, "\"initial\":{},\n\"transitions\":[", list(&json.initial)).expect("string");
    for (i, &[s, a, next, p]) in json.transitions.iter().enumerate() {
        let sep = if i == 0 { "\n" } else { ",\n" };
        write!(out, "{sep}[{},{},{},{}]", s as u64, a as u64, next as u64, num(p)).expect("string");
    }
    match &json.features {
        FeaturesJson::Dense(rows) => {
            out.push_str("],\n\"features\":[");
            for (i, row) in rows.iter().enumerate() {
                let sep = if i == 0 { "\n" } else { ",\n" };
                write!(out, "{sep}{}", list(row)).expect("string");
            }
            out.push(']');
        }
        FeaturesJson::Sparse(sparse) => {
            write!(out, "],\n\"features\":{{\"n_features\":{},\"rows\":[", sparse.n_features).expect("string");
            for (i, row) in sparse.rows.iter().enumerate() {
                let sep = if i == 0 { "\n" } else { ",\n" };
                let pairs: Vec<String> =
                    row.iter().map(|pair| format!("[{},{}]", pair.index as u64, compact(pair.value))).collect();
                write!(out, "{sep}[{}]", pairs.join(",")).expect("string");
            }
            out.push_str("]}");
        }
    }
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
#[serde(deny_unknown_fields, expecting = "a demonstrations object {\"trajectories\": [...]}")]
pub struct DemosJson {
    /// The trajectories.
    pub trajectories: Vec<TrajectoryJson>,
}

/// One trajectory of a demonstrations file; extra fields (such as per-step features)
/// are kept but not read.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(expecting = "a trajectory object {\"states\": [...]}")]
pub struct TrajectoryJson {
    /// Visited states.
    #[serde(deserialize_with = "integers")]
    pub states: Vec<usize>,
    /// Actions taken, one per state (optional).
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "optional_integers")]
    pub actions: Option<Vec<usize>>,
    /// Anything else a producer recorded (each name once, as the named fields).
    #[serde(flatten, deserialize_with = "unique_fields")]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// A map that refuses a repeated key, as serde refuses a repeated named field (a
/// `BTreeMap` would keep the last one silently).
fn unique_fields<'de, D: serde::Deserializer<'de>>(
    deserializer: D,
) -> std::result::Result<BTreeMap<String, serde_json::Value>, D::Error> {
    struct Unique;
    impl<'de> serde::de::Visitor<'de> for Unique {
        type Value = BTreeMap<String, serde_json::Value>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("the trajectory's other fields")
        }
        fn visit_map<M: serde::de::MapAccess<'de>>(self, mut map: M) -> std::result::Result<Self::Value, M::Error> {
            let mut fields = BTreeMap::new();
            while let Some((key, value)) = map.next_entry::<String, serde_json::Value>()? {
                if fields.contains_key(&key) {
                    return Err(serde::de::Error::custom(format!("duplicate field `{key}`")));
                }
                fields.insert(key, value);
            }
            Ok(fields)
        }
    }
    deserializer.deserialize_map(Unique)
}

/// Reads and checks demonstrations against an MDP's sizes. A trajectory may carry
/// per-step feature vectors under `features` (as `apprentice highway drive` records);
/// when present, each must have `n_features` entries.
pub fn read_demos(path: &Path, n_states: usize, n_actions: usize, n_features: usize) -> Result<Vec<Trajectory>> {
    read_demos_with_extras(path, n_states, n_actions, n_features).map(|(trajectories, _)| trajectories)
}

/// The extra fields of a trajectory of a demonstrations file (its recorded
/// `features`, say), by name.
pub type Extras = BTreeMap<String, serde_json::Value>;

/// [`read_demos`], with each trajectory's [`Extras`] as read, in the same order: the
/// file is read once (a pipe or `/dev/stdin` cannot be read twice).
pub fn read_demos_with_extras(
    path: &Path,
    n_states: usize,
    n_actions: usize,
    n_features: usize,
) -> Result<(Vec<Trajectory>, Vec<Extras>)> {
    let bytes = std::fs::read(path).map_err(|source| FormatError::Io { path: path.to_owned(), source })?;
    if bytes.is_empty() {
        return Err(FormatError::invalid(path, "file is empty"));
    }
    require_object(path, &bytes)?;
    let demos: DemosJson = parse_json(path, &bytes)?;
    if demos.trajectories.is_empty() {
        return Err(FormatError::invalid(path, "demonstrations hold no trajectory"));
    }
    for (i, t) in demos.trajectories.iter().enumerate() {
        let Some(features) = t.extra.get("features").filter(|f| !f.is_null()) else { continue };
        let rows = features.as_array().ok_or_else(|| {
            FormatError::invalid(path, format!("trajectory {i}: features is not a list of per-step vectors"))
        })?;
        if rows.len() != t.states.len() {
            return Err(FormatError::invalid(
                path,
                format!("trajectory {i} has {} feature vectors for {} states", rows.len(), t.states.len()),
            ));
        }
        for (step, row) in rows.iter().enumerate() {
            let numbers = row.as_array().filter(|r| r.iter().all(serde_json::Value::is_number));
            let problem = match numbers {
                None => "is not a list of numbers".to_owned(),
                Some(r) if r.len() != n_features => {
                    format!("has {} values, expected {n_features} (the mdp's k)", r.len())
                }
                Some(_) => continue,
            };
            return Err(FormatError::invalid(path, format!("trajectory {i}, step {step}: features {problem}")));
        }
    }
    let (trajectories, extras): (Vec<Trajectory>, Vec<Extras>) =
        demos.trajectories.into_iter().map(|t| (Trajectory { states: t.states, actions: t.actions }, t.extra)).unzip();
    for (i, t) in trajectories.iter().enumerate() {
        t.validate(i, n_states, n_actions).map_err(|e| FormatError::invalid(path, e))?;
    }
    Ok((trajectories, extras))
}

/// Writes trajectories as a demonstrations file (moved, not copied: `sample` may hold
/// 10^8 steps).
pub fn demos_to_json(trajectories: Vec<Trajectory>) -> DemosJson {
    DemosJson {
        trajectories: trajectories
            .into_iter()
            .map(|t| TrajectoryJson { states: t.states, actions: t.actions, extra: BTreeMap::new() })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use mdp_core::{Policy, Reward, features_from_visitation};
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};

    use super::*;

    /// Dense rows, `density` of the entries in `(0, 1]`, the others `+0` or `-0`.
    fn rows(rng: &mut StdRng, n: usize, k: usize, density: f64) -> Vec<Vec<f64>> {
        (0..n)
            .map(|_| {
                (0..k)
                    .map(|_| match rng.random_range(0.0..1.0) {
                        u if u < density => rng.random_range(1e-3..=1.0),
                        u if u < (1.0 + density) / 2.0 => -0.0,
                        _ => 0.0,
                    })
                    .collect()
            })
            .collect()
    }

    fn state_values(reward: Reward) -> Vec<f64> {
        match reward {
            Reward::State(values) => values,
            Reward::StateAction { .. } => panic!("state features give a state reward"),
        }
    }

    /// Mostly-zero dense rows are kept sparsely, and their rewards and feature
    /// expectations are those of the dense storage to the bit; denser rows stay dense.
    #[test]
    fn mostly_zero_dense_features_are_kept_sparsely_with_the_same_bits() {
        let mut rng = StdRng::seed_from_u64(5);
        let (n, k, n_actions) = (300, 12, 3);
        let dense = Features::from_rows(&rows(&mut rng, n, k, 0.2)).unwrap();
        let sparse = sparse_if_mostly_zero(dense.clone()).unwrap();
        assert!(!dense.is_sparse() && sparse.is_sparse());
        for _ in 0..5 {
            let w: Vec<f64> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
            let (a, b) = (state_values(dense.reward(&w).unwrap()), state_values(sparse.reward(&w).unwrap()));
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
            let mut probabilities: Vec<f64> = (0..n * n_actions).map(|_| rng.random_range(0.0..1.0)).collect();
            for row in probabilities.chunks_mut(n_actions) {
                let total: f64 = row.iter().sum();
                row.iter_mut().for_each(|p| *p /= total);
            }
            let policy = Policy::stochastic(probabilities, n_actions).unwrap();
            let d: Vec<f64> =
                (0..n).map(|_| if rng.random_bool(0.1) { 0.0 } else { rng.random_range(0.0..2.0) }).collect();
            let (a, b) =
                (features_from_visitation(&dense, &policy, &d), features_from_visitation(&sparse, &policy, &d));
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
        let denser = Features::from_rows(&rows(&mut rng, n, k, 0.5)).unwrap();
        assert!(!sparse_if_mostly_zero(denser).unwrap().is_sparse());
    }

    /// The file reader's shortcut from dense rows to the sparse storage gives what the
    /// dense storage and its conversion give: the same storage, the same entries to the
    /// bit, and the same error for every bad file.
    #[test]
    fn dense_rows_read_straight_into_sparse_storage_match_the_conversion() {
        let reference = |rows: &[Vec<f64>]| Features::from_rows(rows).and_then(sparse_if_mostly_zero);
        let mut rng = StdRng::seed_from_u64(9);
        for (n, k, density) in
            [(300, 12, 0.05), (300, 12, 0.2), (300, 12, 0.25), (300, 12, 0.5), (1, 1, 1.0), (7, 64, 0.0)]
        {
            let rows = rows(&mut rng, n, k, density);
            let (a, b) = (features_from_rows(&rows).unwrap(), reference(&rows).unwrap());
            assert_eq!(a.is_sparse(), b.is_sparse(), "{n} x {k} at density {density}");
            for s in 0..n {
                let (ra, rb): (Vec<_>, Vec<_>) = (a.row(s, 0).iter().collect(), b.row(s, 0).iter().collect());
                assert_eq!(ra.len(), rb.len(), "state {s}");
                assert!(ra.iter().zip(&rb).all(|(x, y)| x.0 == y.0 && x.1.to_bits() == y.1.to_bits()), "state {s}");
            }
        }
        let good = rows(&mut rng, 20, 8, 0.1);
        let spoiled = |spoil: fn(&mut Vec<Vec<f64>>)| {
            let mut rows = good.clone();
            spoil(&mut rows);
            rows
        };
        let cases = [
            spoiled(|rows| rows[3].push(0.0)),
            spoiled(|rows| rows[5][2] = 1.5),
            spoiled(|rows| rows[0][7] = f64::NAN),
            spoiled(|rows| rows[9][1] = -0.25),
            Vec::new(),
            vec![Vec::new(); 4],
        ];
        for rows in &cases {
            let (a, b) = (features_from_rows(rows).unwrap_err(), reference(rows).unwrap_err());
            assert_eq!(a.to_string(), b.to_string());
        }
    }
}
