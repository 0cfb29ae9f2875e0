//! `cargo xtask scale`: how the exact solve and the apprenticeship loop grow with the
//! size of the gridworld (issue #7).
//!
//! For each size N of `--sizes` (default 32, 64, 128, 256, 512, 1024; each a multiple of
//! 16):
//!
//! 1. `cargo build --profile dist --bin apprentice` (once; the installed binary's
//!    profile, see the root `Cargo.toml`), then `apprentice gridworld --seed 1
//!    --size N --macrocell 16 --sparse-features --out DIR/grid-N.json`: macrocells of
//!    16 x 16 cells at every size, as in the paper's 128 x 128 world (64 features), so
//!    the features grow with the states: (N / 16)^2, 4096 at 1024 x 1024.
//!    The features are written in the sparse form at every size (the dense form is
//!    refused past 2^26 states x features, which 1024 x 1024 exceeds), so that all sizes
//!    read the same kind of file.
//! 2. `apprentice solve --mdp FILE`: the exact optimal solve for the file's weights.
//! 3. `apprentice learn --mdp FILE --exact-expert --method projection --max-iterations I
//!    --epsilon 0` (I = `--iterations`, default 30), without `--json`: its progress
//!    lines on stderr (`policy k: t = ... elapsed X s`) give the time until policy 0
//!    (the CLI's own clock: file parsing, the expert's solve, `mu_E` and `mu` of the
//!    random `pi^(0)`), the seconds per iteration after policy 0 (`(X_last - X_0) /
//!    (policies - 1)`, from two-decimal prints, so coarse for small sizes) and the
//!    final `t`, reported as `(1 - gamma) t` with `gamma` the file's `"discount"`.
//!
//! Times are wall-clock seconds of whole processes of that binary, measured
//! with `std::time::Instant` around each process: they include reading and parsing the
//! JSON file (which at 1024 x 1024 is about 500 MB), not only the computation. Peak
//! memory is the maximum resident set size reported by GNU time (`/usr/bin/time -f "%e
//! %M" -o FILE`, in KiB); without a working `/usr/bin/time` it is reported as unknown.
//! MB are 10^6 bytes. Each size runs once, one process at a time.
//!
//! Outputs in DIR (default `target/scale`): `scale.csv` (rewritten atomically after
//! each size, so an interrupted run keeps every size it finished), and at the end
//! `scale.svg` and `scale.png` (log-log seconds against states for solve and learn,
//! each with a dashed slope-1 reference through its smallest point). Printed: the
//! table in markdown and the least-squares slope of log seconds on log states, fitted
//! over the sizes from 128 up (over all sizes when fewer than two are that large).
//! Each gridworld file is deleted after it is measured, unless `--keep`.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

/// Cells per side of a macrocell at every size (the paper's 16).
const MACROCELLS: usize = 16;

/// The smallest size included in the fitted slopes (when at least two sizes are).
const FIT_FROM: usize = 128;

/// Arguments of `cargo xtask scale`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Gridworld sizes N (cells per side), comma-separated, each a multiple of 16 from 32.
    #[arg(long, value_delimiter = ',', value_parser = parse_size, default_value = "32,64,128,256,512,1024")]
    sizes: Vec<usize>,
    /// Projection iterations of `apprentice learn` (its --max-iterations).
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(1..))]
    iterations: u32,
    /// Output directory (default target/scale).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Keep the gridworld files DIR/grid-N.json (1024 x 1024 is about 500 MB).
    #[arg(long)]
    keep: bool,
}

fn parse_size(text: &str) -> Result<usize, String> {
    let n: usize = text
        .trim()
        .parse()
        .map_err(|_| format!("size {text:?} is not a whole number of cells per side (e.g. --sizes 32,64,128)"))?;
    if n < 2 * MACROCELLS || !n.is_multiple_of(MACROCELLS) {
        return Err(format!(
            "size {n} is not a multiple of {MACROCELLS} of at least {} (macrocells of 16 x 16 cells, two per side at least)",
            2 * MACROCELLS
        ));
    }
    Ok(n)
}

/// One measured process.
struct Measured {
    seconds: f64,
    /// Maximum resident set size in bytes, when GNU time is available.
    peak_bytes: Option<f64>,
    stderr: String,
}

/// One size's results.
struct Row {
    size: usize,
    states: usize,
    features: usize,
    file_mb: f64,
    solve: Measured,
    learn: Measured,
    /// The CLI's elapsed seconds at policy 0.
    to_policy0: Option<f64>,
    /// Seconds per iteration after policy 0.
    per_iteration: Option<f64>,
    final_scaled_t: f64,
}

/// Runs `program args` as a whole process, under GNU time when `time_file` is given.
fn measure(program: &Path, args: &[&str], time_file: Option<&Path>, what: &str) -> Result<Measured, String> {
    let mut command = match time_file {
        Some(file) => {
            let mut c = Command::new("/usr/bin/time");
            c.args(["-f", "%e %M", "-o"]).arg(file).arg(program);
            c
        }
        None => Command::new(program),
    };
    command.args(args);
    let started = Instant::now();
    let out = command.output().map_err(|e| format!("{what}: {e}"))?;
    let seconds = started.elapsed().as_secs_f64();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    if !out.status.success() {
        return Err(format!("{what} failed ({}): {}", out.status, stderr.trim()));
    }
    let peak_bytes = match time_file {
        Some(file) => {
            let text = std::fs::read_to_string(file).map_err(|e| format!("{}: {e}", file.display()))?;
            let _ = std::fs::remove_file(file);
            let kib = text.lines().last().and_then(|l| l.split_whitespace().nth(1)).and_then(|m| m.parse::<f64>().ok());
            Some(
                kib.ok_or_else(|| format!("{what}: cannot read the peak memory from /usr/bin/time's {text:?}"))?
                    * 1024.0,
            )
        }
        None => None,
    };
    Ok(Measured { seconds, peak_bytes, stderr })
}

/// Whether `/usr/bin/time` is GNU time (understands `-f` and `-o`).
fn gnu_time(dir: &Path) -> bool {
    let file = dir.join(".time-probe");
    let ok = Path::new("/usr/bin/time").exists()
        && Command::new("/usr/bin/time")
            .args(["-f", "%e %M", "-o"])
            .arg(&file)
            .arg("true")
            .output()
            .is_ok_and(|o| o.status.success())
        && std::fs::read_to_string(&file).is_ok_and(|t| t.split_whitespace().count() == 2);
    let _ = std::fs::remove_file(&file);
    ok
}

/// The number after `"key":` in `text`.
fn json_number(text: &str, key: &str) -> Option<f64> {
    let start = text.find(&format!("\"{key}\":"))? + key.len() + 3;
    let rest = text[start..].trim_start();
    let end = rest.find(|c: char| !(c.is_ascii_digit() || "+-.eE".contains(c))).unwrap_or(rest.len());
    rest[..end].parse().ok()
}

/// `(states, discount, features)` of a gridworld file, from its first and last bytes
/// (the writer puts `"states"` and `"discount"` first and `"reward_weights"` last), so
/// that a 500 MB file is not parsed here.
fn file_header(path: &Path) -> Result<(usize, f64, usize), String> {
    use std::io::{Read, Seek, SeekFrom};
    let e = |e: std::io::Error| format!("{}: {e}", path.display());
    let mut file = std::fs::File::open(path).map_err(e)?;
    let mut head = vec![0; 4096];
    let n = file.read(&mut head).map_err(e)?;
    let head = String::from_utf8_lossy(&head[..n]);
    let len = file.metadata().map_err(e)?.len();
    file.seek(SeekFrom::Start(len.saturating_sub(1 << 16))).map_err(e)?;
    let mut tail = String::new();
    file.read_to_string(&mut tail).map_err(e)?;
    let missing = |what: &str| format!("{}: no {what} where the gridworld writer puts it", path.display());
    let states = json_number(&head, "states").ok_or_else(|| missing("\"states\""))?;
    let discount = json_number(&head, "discount").ok_or_else(|| missing("\"discount\""))?;
    let weights = tail.rfind("\"reward_weights\":[").ok_or_else(|| missing("\"reward_weights\""))?;
    let list = &tail[weights + "\"reward_weights\":[".len()..];
    let list = &list[..list.find(']').ok_or_else(|| missing("end of \"reward_weights\""))?];
    let features = list.split(',').filter(|x| !x.trim().is_empty()).count();
    Ok((states as usize, discount, features))
}

/// From learn's progress lines: `(elapsed at policy 0, seconds per iteration after it,
/// last t)`.
fn progress(stderr: &str) -> Result<(Option<f64>, Option<f64>, f64), String> {
    let mut elapsed = Vec::new();
    let mut last_t = None;
    for line in stderr.lines().filter(|l| l.starts_with("policy ")) {
        let field = |key: &str| {
            let start = line.find(key)? + key.len();
            line[start..].split_whitespace().next()?.parse::<f64>().ok()
        };
        last_t = Some(field(": t = ").ok_or_else(|| format!("apprentice learn: cannot read t in {line:?}"))?);
        elapsed.push(field("elapsed ").ok_or_else(|| format!("apprentice learn: cannot read elapsed in {line:?}"))?);
    }
    let t = last_t.ok_or_else(|| format!("apprentice learn printed no progress lines: {:?}", stderr.trim()))?;
    let per_iteration = match elapsed.as_slice() {
        [first, .., last] => Some((last - first) / (elapsed.len() - 1) as f64),
        _ => None,
    };
    Ok((elapsed.first().copied(), per_iteration, t))
}

/// Removes a gridworld file when dropped (also on errors), unless kept.
struct Remove<'a>(&'a Path, bool);

impl Drop for Remove<'_> {
    fn drop(&mut self) {
        if !self.1 {
            let _ = std::fs::remove_file(self.0);
        }
    }
}

fn cell(x: Option<f64>, digits: usize) -> String {
    x.map_or_else(String::new, |x| format!("{x:.digits$}"))
}

fn mb(m: &Measured) -> Option<f64> {
    m.peak_bytes.map(|b| b / 1e6)
}

const HEADER: &str = "size,states,features,file_mb,solve_s,solve_peak_mb,learn_s,learn_peak_mb,\
                      learn_s_to_policy0,learn_s_per_iteration_after_policy0,final_scaled_t";

fn csv(rows: &[Row]) -> String {
    let mut out = format!("{HEADER}\n");
    for r in rows {
        out += &format!(
            "{},{},{},{:.3},{:.4},{},{:.4},{},{},{},{:.6e}\n",
            r.size,
            r.states,
            r.features,
            r.file_mb,
            r.solve.seconds,
            cell(mb(&r.solve), 1),
            r.learn.seconds,
            cell(mb(&r.learn), 1),
            cell(r.to_policy0, 2),
            cell(r.per_iteration, 5),
            r.final_scaled_t
        );
    }
    out
}

fn markdown(rows: &[Row], iterations: u32) -> String {
    let unknown = |x: Option<f64>, digits: usize| x.map_or_else(|| "unknown".to_owned(), |x| format!("{x:.digits$}"));
    let mut out = format!(
        "| size | states | features | file MB | solve s | solve peak MB | learn s | learn peak MB | \
         learn s to policy 0 | learn s/iteration after policy 0 | final (1-gamma) t ({iterations} iterations) |\n\
         |---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n"
    );
    for r in rows {
        out += &format!(
            "| {0}x{0} | {1} | {2} | {3:.1} | {4:.3} | {5} | {6:.3} | {7} | {8} | {9} | {10:.4e} |\n",
            r.size,
            r.states,
            r.features,
            r.file_mb,
            r.solve.seconds,
            unknown(mb(&r.solve), 1),
            r.learn.seconds,
            unknown(mb(&r.learn), 1),
            unknown(r.to_policy0, 2),
            unknown(r.per_iteration, 4),
            r.final_scaled_t
        );
    }
    out
}

/// Least-squares slope of `ln y` on `ln x`; `None` for fewer than two distinct `x`.
fn loglog_slope(points: &[(f64, f64)]) -> Option<f64> {
    let n = points.len() as f64;
    let logs: Vec<(f64, f64)> = points.iter().map(|&(x, y)| (x.ln(), y.ln())).collect();
    let (mx, my) = (logs.iter().map(|p| p.0).sum::<f64>() / n, logs.iter().map(|p| p.1).sum::<f64>() / n);
    let sxx: f64 = logs.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = logs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (points.len() >= 2 && sxx > 0.0).then(|| sxy / sxx)
}

/// Prints the fitted slopes and says over which sizes they were fitted.
fn print_slopes(rows: &[Row]) {
    let large: Vec<&Row> = rows.iter().filter(|r| r.size >= FIT_FROM).collect();
    let (fitted, range) = if large.len() >= 2 {
        (large, format!("sizes >= {FIT_FROM}"))
    } else {
        (rows.iter().collect(), format!("all sizes (fewer than two sizes >= {FIT_FROM})"))
    };
    let sizes: Vec<String> = fitted.iter().map(|r| r.size.to_string()).collect();
    let states: Vec<usize> = fitted.iter().map(|r| r.states).collect();
    println!(
        "\nlog-log slope of seconds on states (least squares), fitted over {range}: N = {} ({} to {} states, {} point(s); 1 = linear):",
        sizes.join(", "),
        states.iter().min().unwrap_or(&0),
        states.iter().max().unwrap_or(&0),
        fitted.len()
    );
    let slope = |f: &dyn Fn(&Row) -> Option<f64>| {
        let points: Option<Vec<(f64, f64)>> = fitted.iter().map(|r| f(r).map(|y| (r.states as f64, y))).collect();
        points
            .as_deref()
            .and_then(loglog_slope)
            .map_or_else(|| "n/a (needs two sizes)".to_owned(), |s| format!("{s:.2}"))
    };
    println!("- solve: {}", slope(&|r| Some(r.solve.seconds)));
    println!("- learn: {}", slope(&|r| Some(r.learn.seconds)));
    println!("- learn s/iteration after policy 0: {}", slope(&|r| r.per_iteration.filter(|&s| s > 0.0)));
}

/// Entry point.
pub fn run(args: &Args) -> Result<(), String> {
    let root = crate::workspace_root();
    let out = args.out.clone().unwrap_or_else(|| root.join("target").join("scale"));
    std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;

    let cargo = crate::cargo();
    let status = Command::new(cargo)
        .args(["build", "--profile", "dist", "--bin", "apprentice"])
        .current_dir(&root)
        .status()
        .map_err(|e| format!("running cargo build: {e}"))?;
    if !status.success() {
        return Err(format!("cargo build --profile dist --bin apprentice failed ({status})"));
    }
    let apprentice = crate::dist_apprentice();
    let time_file = out.join(".time");
    let time_file = gnu_time(&out).then_some(time_file.as_path());
    if time_file.is_none() {
        eprintln!("scale: no GNU /usr/bin/time, peak memory is reported as unknown");
    }

    let iterations = args.iterations.to_string();
    let mut rows: Vec<Row> = Vec::new();
    for &size in &args.sizes {
        let grid = out.join(format!("grid-{size}.json"));
        let grid_arg = grid.to_str().ok_or_else(|| format!("{}: not UTF-8", grid.display()))?;
        let _remove = Remove(&grid, args.keep);
        let (n, m) = (size.to_string(), MACROCELLS.to_string());
        eprintln!("scale: {size}x{size}: writing {}", grid.display());
        measure(
            &apprentice,
            &["gridworld", "--seed", "1", "--size", &n, "--macrocell", &m, "--sparse-features", "--out", grid_arg],
            None,
            "apprentice gridworld",
        )?;
        let file_mb = std::fs::metadata(&grid).map_err(|e| format!("{}: {e}", grid.display()))?.len() as f64 / 1e6;
        let (states, discount, features) = file_header(&grid)?;

        eprintln!("scale: {size}x{size}: apprentice solve");
        let solve = measure(&apprentice, &["solve", "--mdp", grid_arg], time_file, "apprentice solve")?;
        eprintln!("scale: {size}x{size}: apprentice learn ({iterations} projection iterations)");
        let learn_args = [
            "learn",
            "--mdp",
            grid_arg,
            "--exact-expert",
            "--method",
            "projection",
            "--max-iterations",
            &iterations,
            "--epsilon",
            "0",
        ];
        let learn = measure(&apprentice, &learn_args, time_file, "apprentice learn")?;
        let (to_policy0, per_iteration, t) = progress(&learn.stderr)?;
        let row = Row {
            size,
            states,
            features,
            file_mb,
            solve,
            learn,
            to_policy0,
            per_iteration,
            final_scaled_t: (1.0 - discount) * t,
        };
        eprintln!(
            "scale: {size}x{size}: {states} states, solve {:.3} s, learn {:.3} s",
            row.solve.seconds, row.learn.seconds
        );
        rows.push(row);
        let path = out.join("scale.csv");
        apprentice::output::write_atomically(&path, csv(&rows).as_bytes())
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }

    println!(
        "gridworld (seed 1, macrocells of {MACROCELLS}x{MACROCELLS} cells, sparse features), exact expert, projection, \
         {} iterations; whole processes of target/dist/apprentice (file parsing included), one run each:\n",
        args.iterations
    );
    print!("{}", markdown(&rows, args.iterations));
    print_slopes(&rows);

    let points = |f: fn(&Row) -> f64| rows.iter().map(|r| (r.states as f64, f(r))).collect::<Vec<_>>();
    let caption = format!("Scale: gridworld, {MACROCELLS}x{MACROCELLS}-cell macrocells, whole processes");
    crate::plot::scale(
        &out,
        &caption,
        &[
            ("apprentice solve (exact optimal solve)", points(|r| r.solve.seconds)),
            (&format!("apprentice learn ({} projection iterations)", args.iterations), points(|r| r.learn.seconds)),
        ],
    )?;
    println!("\nwrote scale.csv, scale.svg, scale.png in {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_must_be_multiples_of_16() {
        assert_eq!(parse_size("128"), Ok(128));
        assert!(parse_size("100").is_err());
        assert!(parse_size("0").is_err());
        assert!(parse_size("1k").is_err());
    }

    #[test]
    fn progress_lines() {
        let stderr = "policy   0: t = 3.9e1  (1 - gamma) t = 3.9e-1  elapsed 0.50 s\n\
                      policy   1: t = 2.0e1  (1 - gamma) t = 2.0e-1  elapsed 0.70 s\n\
                      policy   2: t = 1.0e1  (1 - gamma) t = 1.0e-1  elapsed 0.90 s\n";
        let (first, per, t) = progress(stderr).unwrap();
        assert_eq!(first, Some(0.5));
        assert!((per.unwrap() - 0.2).abs() < 1e-12);
        assert!((t - 10.0).abs() < 1e-12);
    }

    #[test]
    fn slope_of_a_power_law() {
        let points: Vec<(f64, f64)> = [1.0, 4.0, 16.0].iter().map(|&x: &f64| (x, 3.0 * x.powf(1.5))).collect();
        assert!((loglog_slope(&points).unwrap() - 1.5).abs() < 1e-12);
        assert_eq!(loglog_slope(&points[..1]), None);
    }

    #[test]
    fn plot_of_six_sizes() {
        let dir = tempfile::tempdir().unwrap();
        let states = [1024.0, 4096.0, 16384.0, 65536.0, 262144.0, 1048576.0];
        let solve: Vec<(f64, f64)> = states.iter().map(|&s: &f64| (s, 2e-5 * s)).collect();
        let learn: Vec<(f64, f64)> = states.iter().map(|&s: &f64| (s, 0.25 + 1e-4 * s.powf(1.1))).collect();
        crate::plot::scale(dir.path(), "test", &[("solve", solve), ("learn", learn)]).unwrap();
        assert!(dir.path().join("scale.svg").exists() && dir.path().join("scale.png").exists());
    }

    #[test]
    fn header_numbers() {
        let text = "{\"states\":1024,\"actions\":4,\"discount\":0.99,\"initial\":[";
        assert_eq!(json_number(text, "states"), Some(1024.0));
        assert_eq!(json_number(text, "discount"), Some(0.99));
    }
}
