//! `cargo xtask reproduce-figures`: runs the experiments crate's runs that are not
//! finished yet, appends each finished run to `DIR/runs.jsonl` as soon as it ends,
//! and writes the CSV tables and plots once every run of a figure is there.

use std::collections::BTreeMap;
use std::fs::OpenOptions;
use std::io::{IsTerminal, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use experiments::fig3::{self, Fig3Config, Fig3Run};
use experiments::fig4::{self, Fig4Config, Fig4Run};
use experiments::fig4_methods::{self, Fig4MethodsConfig, Fig4MethodsRun};
use rayon::prelude::*;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::{Value, json};

use crate::plot;

/// Which output to make.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Only {
    /// Figure 3: convergence of max-margin and projection.
    Fig3,
    /// Figure 4: performance against the number of expert trajectories.
    Fig4,
    /// Table 1: the five driving styles of the highway simulator (Sec. 5.2).
    Table1,
    /// Figure 4 with the methods beyond the paper (LPAL, MWAL, MaxEnt); slow at the
    /// paper's scale, so only made when asked for.
    Fig4Methods,
}

/// `--shard I/N`: only the runs whose index is `I` modulo `N`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    index: usize,
    count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (i, n) = s.split_once('/').ok_or_else(|| format!("shard {s:?} is not of the form I/N"))?;
        let index = i.trim().parse().map_err(|_| format!("shard index {i:?} is not a number"))?;
        let count: usize = n.trim().parse().map_err(|_| format!("shard count {n:?} is not a number"))?;
        if count == 0 || index >= count {
            return Err(format!("shard {s:?}: expected 0 <= I < N"));
        }
        Ok(Self { index, count })
    }
}

impl Shard {
    fn includes(self, run: usize) -> bool {
        run % self.count == self.index
    }
}

/// The options of `reproduce-figures`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A small version for CI (seconds); its default DIR is target/figures-quick, so that
    /// it never overwrites the committed full-scale figures.
    #[arg(long)]
    quick: bool,
    /// Make only one output (fig4-methods is made only when asked for).
    #[arg(long, value_enum)]
    only: Option<Only>,
    /// Output directory (default docs/figures, or target/figures-quick with --quick).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run only every N-th run of Figures 3 and 4 starting at I (for batch systems);
    /// merge by concatenating the runs.jsonl files and running again without --shard,
    /// which also makes Table 1.
    #[arg(long)]
    shard: Option<Shard>,
}

/// Entry point.
pub fn reproduce(args: &Args) -> Result<(), String> {
    let started = Instant::now();
    let out = match &args.out {
        Some(dir) => dir.clone(),
        None if args.quick => crate::workspace_root().join("target/figures-quick"),
        None => crate::workspace_root().join("docs/figures"),
    };
    if out.exists() && !out.is_dir() {
        return Err(format!("--out {}: not a directory (the outputs are written into a directory)", out.display()));
    }
    std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    let store = Store::open(&out.join("runs.jsonl"))?;
    let mut timings = Vec::new();
    if args.only.is_none_or(|o| o == Only::Fig3) {
        let t = Instant::now();
        let config = if args.quick { Fig3Config::quick() } else { Fig3Config::paper() };
        let whole = |i: usize, r: &Fig3Run| {
            r.instance == i && [&r.max_margin, &r.projection].iter().all(|c| c.len() == config.iterations + 1)
        };
        let runs = run_missing("fig3", &config, config.runs, args.shard, &store, whole, |i| fig3::run(&config, i))?;
        if let Some(runs) = complete::<Fig3Run>(runs, config.runs, "fig3") {
            let rows = fig3::summarize(&config, &runs);
            let lines = rows.iter().map(|r| format!("{},{},{},{},{}", r.method, r.iteration, r.mean, r.stderr, r.runs));
            write_table(&out, "fig3", "method,iteration,mean,stderr,runs", lines)?;
            plot::fig3(&out, &rows, &config)?;
            eprintln!("fig3: wrote fig3.csv, fig3.svg, fig3.png in {}", out.display());
        }
        timings.push(("fig3", t.elapsed().as_secs_f64()));
    }
    if args.only.is_none_or(|o| o == Only::Fig4) {
        let t = Instant::now();
        let config = if args.quick { Fig4Config::quick() } else { Fig4Config::paper() };
        let whole =
            |i: usize, r: &Fig4Run| r.instance == i && r.points.iter().map(|p| p.m).eq(config.m_values.iter().copied());
        let runs =
            run_missing("fig4", &config, config.instances, args.shard, &store, whole, |i| fig4::run(&config, i))?;
        if let Some(runs) = complete::<Fig4Run>(runs, config.instances, "fig4") {
            let rows = fig4::summarize(&config, &runs);
            let lines = rows.iter().map(|r| format!("{},{},{},{},{}", r.method, r.m, r.mean, r.stderr, r.instances));
            write_table(&out, "fig4", "method,m,mean,stderr,instances", lines)?;
            plot::fig4(&out, &rows, &config)?;
            eprintln!("fig4: wrote fig4.csv, fig4.svg, fig4.png in {}", out.display());
        }
        timings.push(("fig4", t.elapsed().as_secs_f64()));
    }
    // Table 1 is five runs of a different kind, not kept in runs.jsonl: the merge run
    // (without --shard) makes it, so no shard spends its time on it.
    if args.only.is_none_or(|o| o == Only::Table1) {
        if args.shard.is_some() {
            eprintln!(
                "table1: not made under --shard (it is not kept in runs.jsonl); the run that merges the shards makes it"
            );
        } else {
            let t = Instant::now();
            crate::table1::reproduce(&out, args.quick)?;
            timings.push(("table1", t.elapsed().as_secs_f64()));
        }
    }
    if args.only == Some(Only::Fig4Methods) {
        let t = Instant::now();
        let config = if args.quick { Fig4MethodsConfig::quick() } else { Fig4MethodsConfig::paper() };
        let total = config.base.instances;
        let whole = |i: usize, r: &Fig4MethodsRun| {
            r.instance == i && r.points.iter().map(|p| p.m).eq(config.base.m_values.iter().copied())
        };
        let runs =
            run_missing("fig4-methods", &config, total, args.shard, &store, whole, |i| fig4_methods::run(&config, i))?;
        if let Some(runs) = complete::<Fig4MethodsRun>(runs, total, "fig4-methods") {
            let rows = fig4_methods::summarize(&config, &runs);
            let lines = rows.iter().map(|r| format!("{},{},{},{},{}", r.method, r.m, r.mean, r.stderr, r.instances));
            write_table(&out, "fig4-methods", "method,m,mean,stderr,instances", lines)?;
            plot::fig4_methods(&out, &rows, &config)?;
            eprintln!("fig4-methods: wrote fig4-methods.csv, .svg, .png in {}", out.display());
        }
        timings.push(("fig4-methods", t.elapsed().as_secs_f64()));
    }
    let parts: Vec<String> = timings.iter().map(|(name, s)| format!("{name} {s:.1} s")).collect();
    eprintln!("total {:.1} s ({})", started.elapsed().as_secs_f64(), parts.join(", "));
    Ok(())
}

/// Writes `DIR/NAME.csv`: the header, then the lines.
fn write_table(dir: &Path, name: &str, header: &str, lines: impl Iterator<Item = String>) -> Result<(), String> {
    let mut csv = format!("{header}\n");
    lines.for_each(|l| {
        csv.push_str(&l);
        csv.push('\n');
    });
    let path = dir.join(format!("{name}.csv"));
    apprentice::output::write_atomically(&path, csv.as_bytes()).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(())
}

/// The runs of a figure in index order if all `total` are there; otherwise says what
/// is missing and returns `None`.
fn complete<R>(runs: BTreeMap<usize, R>, total: usize, figure: &str) -> Option<Vec<R>> {
    if runs.len() == total {
        Some(runs.into_values().collect())
    } else {
        eprintln!(
            "{figure}: {} of {total} runs finished; the table and plots are written once all are \
             (merge the shards' runs.jsonl and run again without --shard)",
            runs.len()
        );
        None
    }
}

/// Loads the finished runs of `figure` with this `config` (those `whole` accepts for
/// their index: a record that parses but has the wrong shape, a curve cut short, is
/// not used), runs the missing ones that belong to the shard in parallel, appending
/// each to the store as it finishes, and returns every finished run by index.
fn run_missing<C, R>(
    figure: &str,
    config: &C,
    total: usize,
    shard: Option<Shard>,
    store: &Store,
    whole: impl Fn(usize, &R) -> bool,
    run: impl Fn(usize) -> experiments::Result<R> + Sync,
) -> Result<BTreeMap<usize, R>, String>
where
    C: Serialize,
    R: Serialize + DeserializeOwned + Send,
{
    let config_json = serde_json::to_value(config).map_err(|e| e.to_string())?;
    let mut finished: BTreeMap<usize, R> = store.finished(figure, &config_json, whole)?;
    finished.retain(|&i, _| i < total);
    let todo: Vec<usize> =
        (0..total).filter(|&i| shard.is_none_or(|s| s.includes(i)) && !finished.contains_key(&i)).collect();
    if !finished.is_empty() {
        eprintln!("{figure}: reusing {} finished runs from {}", finished.len(), store.path.display());
    }
    let progress = Progress::new(figure, todo.len());
    let done = Mutex::new(Vec::new());
    todo.par_iter().try_for_each(|&i| -> Result<(), String> {
        let t = Instant::now();
        let result = run(i).map_err(|e| format!("{figure} run {i}: {e}"))?;
        store.append(&json!({ "figure": figure, "config": config_json, "index": i, "run": result }))?;
        progress.finished(i, t.elapsed().as_secs_f64());
        done.lock().expect("no panics while holding the lock").push((i, result));
        Ok(())
    })?;
    progress.close();
    finished.extend(done.into_inner().expect("no panics while holding the lock"));
    Ok(finished)
}

/// The JSON Lines file of finished runs: one object per line,
/// `{"figure", "config", "index", "run"}`. Lines are only ever appended.
struct Store {
    path: PathBuf,
    file: Mutex<std::fs::File>,
    lines: Vec<Value>,
}

impl Store {
    fn open(path: &Path) -> Result<Self, String> {
        let err = |e: std::io::Error| format!("{}: {e}", path.display());
        let mut file = OpenOptions::new().read(true).append(true).create(true).open(path).map_err(err)?;
        let mut text = String::new();
        file.read_to_string(&mut text).map_err(err)?;
        let mut lines = Vec::new();
        let mut skipped = Vec::new();
        for (number, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
            // A record is an object with the four fields; anything else (a cut line,
            // `42`, `{"figure": "fig3"}`) is skipped and counted.
            match serde_json::from_str::<Value>(line) {
                Ok(v) if ["figure", "config", "index", "run"].iter().all(|f| v.get(f).is_some()) => lines.push(v),
                _ => skipped.push(number + 1),
            }
        }
        if !skipped.is_empty() {
            let shown: Vec<String> = skipped.iter().take(5).map(usize::to_string).collect();
            eprintln!(
                "{}: skipped {} line(s) that are not whole records (an interrupted write?): line {}{}",
                path.display(),
                skipped.len(),
                shown.join(", "),
                if skipped.len() > 5 { ", ..." } else { "" }
            );
        }
        // A line cut short by a crash must not swallow the next record.
        if !text.is_empty() && !text.ends_with('\n') {
            file.seek(SeekFrom::End(0)).map_err(err)?;
            file.write_all(b"\n").map_err(err)?;
        }
        Ok(Self { path: path.to_owned(), file: Mutex::new(file), lines })
    }

    fn finished<R: DeserializeOwned>(
        &self,
        figure: &str,
        config: &Value,
        whole: impl Fn(usize, &R) -> bool,
    ) -> Result<BTreeMap<usize, R>, String> {
        let mut runs = BTreeMap::new();
        let mut malformed = 0;
        for line in &self.lines {
            if line["figure"] != figure || &line["config"] != config {
                continue;
            }
            let Some(index) = line["index"].as_u64() else { continue };
            let run = serde_json::from_value::<R>(line["run"].clone()).ok().filter(|r| whole(index as usize, r));
            if run.is_none() {
                malformed += 1;
            }
            if let Some(run) = run {
                match runs.entry(index as usize) {
                    std::collections::btree_map::Entry::Vacant(slot) => _ = slot.insert(run),
                    std::collections::btree_map::Entry::Occupied(_) => {
                        // Two shards' files merged twice, or a run appended again: the first
                        // record stands, and the user is told.
                        eprintln!(
                            "{}: {figure} run {index} is recorded more than once; the first is used",
                            self.path.display()
                        );
                    }
                }
            }
        }
        if malformed > 0 {
            eprintln!(
                "{}: {malformed} {figure} record(s) of this configuration do not hold a whole run; run again",
                self.path.display()
            );
        }
        Ok(runs)
    }

    fn append(&self, record: &Value) -> Result<(), String> {
        let mut line = serde_json::to_string(record).map_err(|e| e.to_string())?;
        line.push('\n');
        let mut file = self.file.lock().map_err(|_| "runs.jsonl lock poisoned".to_owned())?;
        file.write_all(line.as_bytes())
            .and_then(|()| file.sync_data())
            .map_err(|e| format!("{}: {e}", self.path.display()))
    }
}

/// An indicatif bar on a terminal; a plain line per finished run otherwise.
struct Progress {
    figure: String,
    total: usize,
    count: Mutex<usize>,
    bar: Option<indicatif::ProgressBar>,
}

impl Progress {
    fn new(figure: &str, total: usize) -> Self {
        let bar = (std::io::stderr().is_terminal() && total > 0).then(|| {
            let bar = indicatif::ProgressBar::new(total as u64);
            let style = indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:40}] {pos}/{len} runs, {elapsed} elapsed, eta {eta}",
            )
            .expect("valid template")
            .progress_chars("=> ");
            bar.set_style(style);
            bar.set_prefix(figure.to_owned());
            bar
        });
        if total > 0 && bar.is_none() {
            eprintln!("{figure}: {total} runs to do");
        }
        Self { figure: figure.to_owned(), total, count: Mutex::new(0), bar }
    }

    fn finished(&self, index: usize, seconds: f64) {
        let mut count = self.count.lock().expect("no panics while holding the lock");
        *count += 1;
        match &self.bar {
            Some(bar) => bar.inc(1),
            None => eprintln!("{}: run {index} finished in {seconds:.1} s ({}/{})", self.figure, *count, self.total),
        }
    }

    fn close(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_runs() {
        let shards: Vec<Shard> = (0..3).map(|i| format!("{i}/3").parse().unwrap()).collect();
        for run in 0..20 {
            assert_eq!(shards.iter().filter(|s| s.includes(run)).count(), 1);
        }
        assert!("3/3".parse::<Shard>().is_err());
        assert!("1-3".parse::<Shard>().is_err());
        assert!("a/3".parse::<Shard>().is_err());
    }

    #[test]
    fn a_file_as_out_is_refused_and_a_shard_leaves_table1_to_the_merge() {
        let dir = std::env::temp_dir().join(format!("xtask-out-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("afile");
        std::fs::write(&file, "kept").unwrap();
        let args = |out: &std::path::Path, shard: Option<&str>| Args {
            quick: true,
            only: Some(Only::Table1),
            out: Some(out.to_path_buf()),
            shard: shard.map(|s| s.parse().unwrap()),
        };
        let error = reproduce(&args(&file, None)).unwrap_err();
        assert!(error.contains("afile: not a directory"), "{error}");
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "kept");
        // Under --shard, Table 1 is not made (by shard 0 either): only runs.jsonl is there.
        let out = dir.join("shard");
        reproduce(&args(&out, Some("0/2"))).unwrap();
        let names: Vec<_> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, ["runs.jsonl"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_store_survives_a_cut_line_and_keeps_other_configs() {
        let dir = std::env::temp_dir().join(format!("xtask-store-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("runs.jsonl");
        let a = json!({"figure": "fig3", "config": {"n": 1}, "index": 0, "run": 5});
        let b = json!({"figure": "fig3", "config": {"n": 2}, "index": 0, "run": 6});
        std::fs::write(&path, format!("{a}\n{b}\n{{\"figure\": \"fig3\", \"conf")).unwrap();
        let store = Store::open(&path).unwrap();
        let runs: BTreeMap<usize, i64> = store.finished("fig3", &json!({"n": 1}), |_, _| true).unwrap();
        assert_eq!(runs.into_iter().collect::<Vec<_>>(), [(0, 5)]);
        store.append(&json!({"figure": "fig3", "config": {"n": 1}, "index": 1, "run": 7})).unwrap();
        drop(store);
        let store = Store::open(&path).unwrap();
        let runs: BTreeMap<usize, i64> = store.finished("fig3", &json!({"n": 1}), |_, _| true).unwrap();
        assert_eq!(runs.into_iter().collect::<Vec<_>>(), [(0, 5), (1, 7)]);
        let other: BTreeMap<usize, i64> = store.finished("fig3", &json!({"n": 2}), |_, _| true).unwrap();
        assert_eq!(other.len(), 1, "runs of other configs are kept");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn lines_that_are_not_records_are_skipped_and_a_repeated_run_keeps_the_first() {
        let dir = std::env::temp_dir().join(format!("xtask-records-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("runs.jsonl");
        let record = |index: u64, run: i64| json!({"figure": "fig3", "config": {"n": 1}, "index": index, "run": run});
        let text =
            format!("42\n[1, 2]\n{{\"figure\": \"fig3\"}}\n{}\n{}\n{}\n", record(0, 5), record(0, 9), record(1, 7));
        std::fs::write(&path, text).unwrap();
        let store = Store::open(&path).unwrap();
        assert_eq!(store.lines.len(), 3, "the three non-records are not loaded");
        let runs: BTreeMap<usize, i64> = store.finished("fig3", &json!({"n": 1}), |_, _| true).unwrap();
        assert_eq!(runs.into_iter().collect::<Vec<_>>(), [(0, 5), (1, 7)]);
        // A record that parses but is not a whole run (here: a run of 5) is passed
        // over, and a later whole one of the same index is used.
        let runs: BTreeMap<usize, i64> = store.finished("fig3", &json!({"n": 1}), |_, &r| r != 5).unwrap();
        assert_eq!(runs.into_iter().collect::<Vec<_>>(), [(0, 9), (1, 7)]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
