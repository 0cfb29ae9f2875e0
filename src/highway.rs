//! `apprentice highway`: drive the simulator of Sec. 5.2 yourself (a terminal game,
//! or a script of actions), record the drive as a demonstration, and learn from it.
//! See `docs/highway.md`.

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use apprentice::format::{self, DemosJson, TrajectoryJson};
use apprentice::output::{check_not_input, check_writable, keep_in_temp, write_atomically};
use clap::{Args, Subcommand};
use envs_highway::render::{self, Frame, glyph};
use envs_highway::{Highway, HighwayConfig, HighwayMdp, Lane, StateSpace};
use experiments::table1::{self, Columns, Table1Config};

use crate::{Failure, input, internal, print};

/// `apprentice highway ...`.
#[derive(Debug, Args)]
pub struct HighwayArgs {
    #[command(subcommand)]
    command: HighwayCommand,
}

#[derive(Debug, Subcommand)]
enum HighwayCommand {
    /// Drive the highway in the terminal (or from a script) and record the drive as a
    /// demonstration. Keys: 1-5 steer to offroad-left, left, middle, right,
    /// offroad-right; Left/Right arrows (or a/d) one lane left or right; Esc, q or
    /// Ctrl-C end the drive early (what was driven is saved).
    Drive(DriveArgs),
    /// Learn from a recorded drive (the projection method, --iterations planner calls)
    /// and print its Table 1 row.
    Learn(LearnArgs),
}

#[derive(Debug, Args)]
struct DriveArgs {
    /// Output demonstrations file (the format of `apprentice learn --demos`, with the
    /// features per step).
    #[arg(long)]
    out: PathBuf,
    /// Length of the drive in seconds (10 ticks per second).
    #[arg(long, default_value_t = 120.0, allow_hyphen_values = true)]
    seconds: f64,
    /// Read one action per tick (offroad-left, left, middle, right, offroad-right;
    /// separated by whitespace, `#` starts a comment) instead of the keyboard. The
    /// drive ends with the script or after --seconds, whichever is first.
    #[arg(long)]
    script: Option<PathBuf>,
    /// Seed of the traffic.
    #[arg(long, default_value_t = 0, allow_hyphen_values = true)]
    seed: u64,
}

#[derive(Debug, Args)]
struct LearnArgs {
    /// A demonstrations file recorded by `apprentice highway drive`.
    #[arg(long)]
    demo: PathBuf,
    /// Print exactly one JSON object {"expert", "learned", "weights"} on stdout.
    #[arg(long)]
    json: bool,
    /// Write an animated GIF of the learned driver (30 s) to this file (a name ending
    /// in .gif, or without an extension such as /dev/stdout).
    #[arg(long)]
    render: Option<PathBuf>,
    /// Planner calls of the learning loop (the paper's 30).
    #[arg(long, default_value_t = 30, allow_hyphen_values = true)]
    iterations: usize,
    /// Seed of the random first policy, the Monte Carlo drives and the animation.
    #[arg(long, default_value_t = 0, allow_hyphen_values = true)]
    seed: u64,
}

impl HighwayArgs {
    /// Whether this is `highway drive` in the terminal, which ends on SIGTERM, SIGHUP
    /// or SIGINT by saving the drive (its own signal handling). A drive from
    /// `--script` has none: it is a command like the others.
    pub fn plays(&self) -> bool {
        matches!(&self.command, HighwayCommand::Drive(args) if args.script.is_none())
    }
}

/// Runs `apprentice highway ...`.
pub fn run(args: &HighwayArgs) -> Result<(), Failure> {
    match &args.command {
        HighwayCommand::Drive(args) => drive(args),
        HighwayCommand::Learn(args) => learn(args),
    }
}

/// The longest drive accepted, seconds.
const MAX_SECONDS: f64 = 3600.0;

fn drive(args: &DriveArgs) -> Result<(), Failure> {
    let config = HighwayConfig::default();
    if !(args.seconds.is_finite() && args.seconds > 0.0 && args.seconds <= MAX_SECONDS) {
        return Err(input(format!(
            "--seconds {} is invalid: expected a duration in (0, {MAX_SECONDS}]",
            format::shown(args.seconds)
        )));
    }
    let ticks = (args.seconds * config.hz).round() as usize;
    if ticks == 0 {
        return Err(input(format!(
            "--seconds {} is shorter than one tick ({} s): expected at least {}",
            format::shown(args.seconds),
            1.0 / config.hz,
            0.5 / config.hz
        )));
    }
    check_writable(&args.out).map_err(input)?;
    if let Some(script) = &args.script {
        check_not_input(&args.out, "--out", script, "--script").map_err(input)?;
    }
    let space = StateSpace::new(&config).map_err(internal)?;
    let mut sim = Highway::new(&config, args.seed).map_err(internal)?;
    let mut record = Record::default();
    let ended = match &args.script {
        Some(path) => {
            let script = read_script(path)?;
            for &action in script.iter().take(ticks) {
                record.push(&space, &sim, action)?;
                sim.step(action);
            }
            Ended::Done
        }
        None => {
            if !(std::io::stdin().is_terminal() && std::io::stdout().is_terminal()) {
                return Err(input("the drive needs a terminal (standard input and output); use --script FILE"));
            }
            play(&space, &mut sim, ticks, &mut record)?
        }
    };
    // The terminal may be gone (a hang-up): messages must not panic.
    let say = |text: String| note!("{text}");
    if let Ended::Signal(name, _) = ended {
        say(format!("the drive was ended by {name}"));
    }
    if record.states.is_empty() {
        say("the drive ended before it started; nothing written".to_owned());
        return match ended {
            Ended::Terminal(e) => Err(internal(format!("terminal: {e}"))),
            Ended::Signal(_, signal) => Err(Failure::Signal(signal)),
            Ended::Done => Ok(()),
        };
    }
    let n = record.states.len();
    let collisions = record.features.iter().filter(|phi| phi[config.collision_feature()] > 0.5).count();
    let mut extra = BTreeMap::new();
    extra.insert("features".to_owned(), serde_json::json!(record.features));
    extra.insert("seed".to_owned(), serde_json::json!(args.seed));
    let demos = DemosJson {
        trajectories: vec![TrajectoryJson { states: record.states, actions: Some(record.actions), extra }],
    };
    let bytes = serde_json::to_vec(&demos).map_err(internal)?;
    if let Err(e) = write_atomically(&args.out, &bytes) {
        // Checked before the drive, but the disk can fill or a directory change since:
        // a drive is not lost for that.
        let kept = keep_in_temp("drive.json", &bytes)
            .map_or_else(|_| String::new(), |path| format!("; the drive is kept in {}", path.display()));
        return Err(input(format!("{}: {e}{kept}", args.out.display())));
    }
    say(format!(
        "wrote a drive of {n} ticks ({:.1} s, {collisions} ticks in collision) to {}",
        n as f64 / config.hz,
        args.out.display()
    ));
    match ended {
        Ended::Terminal(e) => Err(internal(format!("terminal: {e} (the drive so far is saved)"))),
        Ended::Signal(_, signal) => Err(Failure::Signal(signal)),
        Ended::Done => Ok(()),
    }
}

/// The drive so far.
#[derive(Debug, Default)]
struct Record {
    states: Vec<usize>,
    actions: Vec<usize>,
    features: Vec<Vec<f64>>,
}

impl Record {
    /// Records the state `sim` is in and the action taken there.
    fn push(&mut self, space: &StateSpace, sim: &Highway, action: Lane) -> Result<(), Failure> {
        self.states.push(space.encode(sim).map_err(internal)?);
        self.actions.push(action.index());
        self.features.push(sim.features());
        Ok(())
    }
}

/// A script of actions: names separated by whitespace; `#` comments to the line's end.
/// A leading UTF-8 byte order mark (as some editors save text) is skipped.
fn read_script(path: &Path) -> Result<Vec<Lane>, Failure> {
    let bytes = std::fs::read(path).map_err(|e| input(format!("{}: {e}", path.display())))?;
    let text = String::from_utf8(bytes)
        .map_err(|_| input(format!("{}: not a text file (invalid UTF-8); expected action names", path.display())))?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let mut actions = Vec::new();
    for (number, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or_default();
        for word in line.split_whitespace() {
            let action = Lane::parse_action(word).ok_or_else(|| {
                let names: Vec<&str> = Lane::ALL.iter().map(|l| l.action_name()).collect();
                input(format!(
                    "{}: line {}: unknown action {word:?}; expected one of {}",
                    path.display(),
                    number + 1,
                    names.join(", ")
                ))
            })?;
            actions.push(action);
        }
    }
    if actions.is_empty() {
        return Err(input(format!("{}: holds no action", path.display())));
    }
    Ok(actions)
}

/// The terminal in game mode (raw, alternate screen, no cursor) until dropped, also
/// on an error or a panic.
struct Screen;

impl Screen {
    fn enter() -> Result<Self, Failure> {
        use crossterm::{cursor, execute, terminal};
        terminal::enable_raw_mode().map_err(|e| internal(format!("terminal: {e}")))?;
        let screen = Screen;
        execute!(std::io::stdout(), terminal::EnterAlternateScreen, cursor::Hide)
            .map_err(|e| internal(format!("terminal: {e}")))?;
        Ok(screen)
    }
}

impl Drop for Screen {
    fn drop(&mut self) {
        use crossterm::{cursor, execute, terminal};
        let _ = execute!(std::io::stdout(), cursor::Show, terminal::LeaveAlternateScreen);
        let _ = terminal::disable_raw_mode();
    }
}

/// What a key asks for.
enum Key {
    Steer(Lane),
    Shift(i32),
    Start,
    Quit,
}

fn key(event: &crossterm::event::Event) -> Option<Key> {
    use crossterm::event::{Event, KeyCode, KeyEventKind, KeyModifiers};
    let Event::Key(k) = event else { return None };
    if k.kind == KeyEventKind::Release {
        return None;
    }
    match k.code {
        KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => Some(Key::Quit),
        KeyCode::Esc | KeyCode::Char('q') => Some(Key::Quit),
        KeyCode::Char(c @ '1'..='5') => Lane::from_index(c as usize - '1' as usize).map(Key::Steer),
        KeyCode::Left | KeyCode::Char('a') => Some(Key::Shift(-1)),
        KeyCode::Right | KeyCode::Char('d') => Some(Key::Shift(1)),
        KeyCode::Char(' ') | KeyCode::Enter => Some(Key::Start),
        _ => None,
    }
}

/// How an interactive drive ended.
enum Ended {
    /// All its ticks, a script's end, or a key that ends it.
    Done,
    /// A signal (SIGTERM, SIGHUP, SIGINT; its name and number), taken as the end of
    /// the drive.
    Signal(&'static str, i32),
    /// The terminal failed (it was closed, say); what was driven is still saved.
    Terminal(std::io::Error),
}

/// The signals that end a drive as Esc does (with the terminal restored and the drive
/// saved) instead of killing the process: what `kill` sends, a closed terminal's
/// hang-up, and an interrupt from outside (Ctrl-C itself is a key in raw mode).
#[cfg(unix)]
const ENDING_SIGNALS: [(i32, &str); 3] = [
    (signal_hook::consts::SIGTERM, "SIGTERM"),
    (signal_hook::consts::SIGHUP, "SIGHUP"),
    (signal_hook::consts::SIGINT, "SIGINT"),
];

/// A signal's flag, set when it arrives, its name and its number.
type Watched = (Arc<AtomicBool>, &'static str, i32);

/// One flag per signal of [`ENDING_SIGNALS`].
#[cfg(unix)]
fn watch_signals() -> Result<Vec<Watched>, Failure> {
    ENDING_SIGNALS
        .iter()
        .map(|&(signal, name)| {
            let flag = Arc::new(AtomicBool::new(false));
            signal_hook::flag::register(signal, Arc::clone(&flag))
                .map_err(|e| internal(format!("cannot watch {name}: {e}")))?;
            Ok((flag, name, signal))
        })
        .collect()
}

#[cfg(not(unix))]
fn watch_signals() -> Result<Vec<Watched>, Failure> {
    Ok(Vec::new())
}

/// The game: waits for a key, then one tick every 0.1 s, drawing the road and taking
/// the latest key as the action until the next one. It checks for an ending signal at
/// least every 0.1 s.
fn play(space: &StateSpace, sim: &mut Highway, ticks: usize, record: &mut Record) -> Result<Ended, Failure> {
    use crossterm::event;
    // A terminal too small for the frame garbles it: refuse (0 x 0 is a size unknown).
    let (cols, rows) = frame_size(sim, ticks);
    if let Ok((have_cols, have_rows)) = crossterm::terminal::size()
        && (have_cols, have_rows) != (0, 0)
        && ((have_cols as usize) < cols || (have_rows as usize) < rows)
    {
        return Err(input(format!(
            "the terminal has {have_cols} columns and {have_rows} lines; the drive needs {cols} x {rows}: \
             enlarge it, or use --script FILE"
        )));
    }
    let signals = watch_signals()?;
    let arrived =
        || signals.iter().find(|(flag, ..)| flag.load(Ordering::Relaxed)).map(|&(_, name, n)| Ended::Signal(name, n));
    let tick = Duration::from_secs_f64(1.0 / sim.config().hz);
    let _screen = Screen::enter()?;
    let mut out = std::io::stdout();
    let mut action = sim.config().start_lane;
    // A terminal error ends the drive with what was recorded; any other is a failure.
    enum Stop {
        Terminal(std::io::Error),
        Failed(Failure),
    }
    impl From<std::io::Error> for Stop {
        fn from(e: std::io::Error) -> Self {
            Stop::Terminal(e)
        }
    }
    let outcome = (|| -> Result<Ended, Stop> {
        draw(&mut out, sim, action, record, ticks, HINTS[0])?;
        loop {
            if let Some(ended) = arrived() {
                return Ok(ended);
            }
            if !event::poll(tick)? {
                continue;
            }
            match key(&event::read()?) {
                Some(Key::Quit) => return Ok(Ended::Done),
                Some(Key::Steer(lane)) => {
                    action = lane;
                    break;
                }
                Some(Key::Shift(d)) => {
                    action = shifted(action, d);
                    break;
                }
                Some(Key::Start) => break,
                None => {}
            }
        }
        let start = Instant::now();
        for t in 0..ticks {
            if let Some(ended) = arrived() {
                return Ok(ended);
            }
            draw(&mut out, sim, action, record, ticks, HINTS[1])?;
            let deadline = start + tick * (t as u32 + 1);
            loop {
                let now = Instant::now();
                if now >= deadline || !event::poll(deadline - now)? {
                    break;
                }
                match key(&event::read()?) {
                    Some(Key::Quit) => return Ok(Ended::Done),
                    Some(Key::Steer(lane)) => action = lane,
                    Some(Key::Shift(d)) => action = shifted(action, d),
                    Some(Key::Start) | None => {}
                }
            }
            record.push(space, sim, action).map_err(Stop::Failed)?;
            sim.step(action);
        }
        Ok(Ended::Done)
    })();
    match outcome {
        Ok(ended) => Ok(ended),
        Err(Stop::Failed(failure)) => Err(failure),
        // A hang-up closes the terminal first: the signal, not the error, ended it.
        Err(Stop::Terminal(e)) => Ok(arrived().unwrap_or(Ended::Terminal(e))),
    }
}

fn shifted(lane: Lane, by: i32) -> Lane {
    Lane::from_index((lane.index() as i32 + by).clamp(0, 4) as usize).expect("in range")
}

/// The text beside the road: the keys and the tally so far.
fn side_panel(action: Lane, done: usize, collisions: usize, ticks: usize) -> [String; 14] {
    [
        "apprentice highway drive".to_owned(),
        String::new(),
        "keys".to_owned(),
        "  1  offroad-left".to_owned(),
        "  2  left lane".to_owned(),
        "  3  middle lane".to_owned(),
        "  4  right lane".to_owned(),
        "  5  offroad-right".to_owned(),
        "  <- ->  (a d)  one lane over".to_owned(),
        "  Esc q Ctrl-C  end".to_owned(),
        String::new(),
        format!("steering to: {}", action.action_name()),
        format!("tick {done} of {ticks}"),
        format!("collisions: {collisions} ticks"),
    ]
}

/// The hints under the road, before and during the drive.
const HINTS: [&str; 2] =
    ["press 1-5, an arrow or space to start; Esc quits", "Esc, q or Ctrl-C ends the drive (it is saved)"];

/// Columns and lines that [`draw`] needs for a drive of `ticks` ticks, at its widest.
fn frame_size(sim: &Highway, ticks: usize) -> (usize, usize) {
    let lines = render::text(sim);
    let widest =
        Lane::ALL.iter().map(|&lane| side_panel(lane, ticks, ticks, ticks)).fold(vec![0; 14], |mut w, side| {
            w.iter_mut().zip(&side).for_each(|(w, s)| *w = (*w).max(s.chars().count()));
            w
        });
    let road = lines
        .iter()
        .enumerate()
        .map(|(row, line)| line.chars().count() + widest.get(row).map_or(0, |w| if *w > 0 { 3 + w } else { 0 }));
    let below = [render::status_width(sim.config(), ticks), HINTS[0].len(), HINTS[1].len()];
    let cols = road.chain(below).max().unwrap_or(0);
    (cols, lines.len() + 2)
}

/// One frame: the road, then the status, the keys and the tally so far.
fn draw(
    out: &mut impl Write,
    sim: &Highway,
    action: Lane,
    record: &Record,
    ticks: usize,
    hint: &str,
) -> std::io::Result<()> {
    use crossterm::style::{Color, Print, ResetColor, SetForegroundColor};
    use crossterm::{cursor::MoveTo, queue, terminal};
    queue!(out, MoveTo(0, 0), terminal::Clear(terminal::ClearType::All))?;
    let lines = render::text(sim);
    let collisions = record.features.iter().filter(|phi| phi[sim.config().collision_feature()] > 0.5).count();
    let side = side_panel(action, record.states.len(), collisions, ticks);
    for (row, line) in lines.iter().enumerate() {
        queue!(out, MoveTo(0, row as u16))?;
        let mut current = None;
        for ch in line.chars() {
            let color = match ch {
                glyph::CAR => Color::Blue,
                glyph::OURS => Color::Red,
                glyph::CRASH => Color::Yellow,
                glyph::SHOULDER => Color::DarkYellow,
                _ => Color::White,
            };
            if current != Some(color) {
                queue!(out, SetForegroundColor(color))?;
                current = Some(color);
            }
            queue!(out, Print(ch))?;
        }
        queue!(out, ResetColor)?;
        if let Some(text) = side.get(row) {
            queue!(out, Print("   "), Print(text))?;
        }
    }
    let below = lines.len() as u16;
    queue!(out, MoveTo(0, below), Print(render::status(sim)), MoveTo(0, below + 1), Print(hint))?;
    out.flush()
}

fn learn(args: &LearnArgs) -> Result<(), Failure> {
    let started = Instant::now();
    let config = HighwayConfig::default();
    let world = HighwayMdp::new(&config).map_err(internal)?;
    let (n_states, k) = (world.mdp().n_states(), config.n_features());
    if args.iterations == 0 {
        return Err(input("--iterations must be at least 1"));
    }
    if let Some(path) = &args.render {
        check_writable(path).map_err(input)?;
        check_not_input(path, "--render", &args.demo, "--demo").map_err(input)?;
        // A GIF under another name (`--render drive.png`) would mislead whoever opens it.
        if let Some(ext) = path.extension().filter(|e| !e.eq_ignore_ascii_case("gif")) {
            return Err(input(format!(
                "--render {}: the animation is written as a GIF, so its name must end in .gif, not .{}",
                path.display(),
                ext.to_string_lossy()
            )));
        }
    }
    let (trajectories, extras) = format::read_demos_with_extras(&args.demo, n_states, Lane::ALL.len(), k)?;
    check_recorded_features(&args.demo, &trajectories, &extras, &world)?;
    let table = Table1Config { iterations: args.iterations, seed: args.seed, ..Table1Config::paper() };
    let quiet = args.json;
    let mut index = 0;
    let mut on_iteration = |it: &irl::Iteration| {
        if !quiet {
            note!(
                "policy {index:>3}: (1 - gamma) t = {:.4}  elapsed {:.1} s",
                (1.0 - config.gamma) * it.t,
                started.elapsed().as_secs_f64()
            );
        }
        index += 1;
    };
    let learned = table1::learn_observed(&world, &trajectories, &table, &mut on_iteration).map_err(internal)?;
    let scale = 1.0 - config.gamma;
    let scaled = |v: &[f64]| Columns::of(&config, &v.iter().map(|x| scale * x).collect::<Vec<f64>>());
    let (expert, learned_mu, weights) =
        (scaled(&learned.mu_expert), scaled(&learned.mu_monte_carlo), Columns::of(&config, &learned.weights));
    if args.json {
        /// The maps in Table 1's column order.
        #[derive(serde::Serialize)]
        struct Row {
            expert: Columns,
            learned: Columns,
            weights: Columns,
        }
        let out = serde_json::to_string(&Row { expert, learned: learned_mu, weights }).map_err(internal)?;
        print(format!("{out}\n").as_bytes())?;
        return render_learned(args, &world, &learned);
    }
    let mut text = format!("{:<16}", "");
    table1::COLUMNS.iter().for_each(|c| text.push_str(&format!("{c:>14}")));
    text.push('\n');
    for (name, row) in [("demonstration", expert), ("learned", learned_mu), ("weights", weights)] {
        text.push_str(&format!("{name:<16}"));
        // A value that rounds to zero prints as 0.0000, not -0.0000.
        row.values().iter().for_each(|&v| text.push_str(&format!("{:>14.4}", if v.abs() < 5e-5 { 0.0 } else { v })));
        text.push('\n');
    }
    if learned.weights.iter().all(|&w| w == 0.0) {
        text.push_str("(weights 0: the heaviest policy picked is pi^(0), the random start, planned for no reward)\n");
    }
    text.push_str(&format!(
        "picked {} ({} planner calls, {:.1} s); feature expectations scaled by 1 - gamma, learned by {} Monte Carlo drives\n",
        learned.pick.describe(),
        learned.outcome.iterations.len() - 1,
        started.elapsed().as_secs_f64(),
        table.rollouts,
    ));
    print(text.as_bytes())?;
    render_learned(args, &world, &learned)
}

/// `--render`: the animation of the learned driver, written after the results are
/// printed, so that a failure to write it loses nothing else.
fn render_learned(args: &LearnArgs, world: &HighwayMdp, learned: &table1::Learned) -> Result<(), Failure> {
    if let Some(path) = &args.render {
        let mut frames = Vec::new();
        table1::drive(world, learned.shown_policy(), 300, args.seed, &mut |sim| frames.push(Frame::draw(sim, 6.0)))
            .map_err(internal)?;
        let mut bytes = Vec::new();
        render::write_gif(&mut bytes, &frames, 10).map_err(internal)?;
        write_atomically(path, &bytes).map_err(|e| input(format!("{}: {e}", path.display())))?;
        if !args.json {
            note!("wrote an animation of the learned driver to {}", path.display());
        }
    }
    Ok(())
}

/// A drive's recorded per-step features (`extras`, as read with the `trajectories` of
/// the file `path`, which is not read again) must be those of its states: a file
/// recorded by another version of the simulator (another state numbering) is rejected.
fn check_recorded_features(
    path: &Path,
    trajectories: &[mdp_core::Trajectory],
    extras: &[format::Extras],
    world: &HighwayMdp,
) -> Result<(), Failure> {
    for (i, (t, extra)) in trajectories.iter().zip(extras).enumerate() {
        // format::read_demos_with_extras checked the states' range and one list of k
        // numbers per state.
        let Some(rows) = extra.get("features").and_then(serde_json::Value::as_array) else { continue };
        for (step, (row, &s)) in rows.iter().zip(&t.states).enumerate() {
            let recorded: Vec<f64> =
                row.as_array().into_iter().flatten().filter_map(serde_json::Value::as_f64).collect();
            let phi = world.features().to_dense(s, 0);
            if recorded.len() != phi.len() || recorded.iter().zip(&phi).any(|(a, b)| (a - b).abs() > 1e-9) {
                return Err(input(format!(
                    "{}: trajectory {i}, step {step}: the recorded features are not those of state {s} \
                     (recorded with another version of the simulator?)",
                    path.display()
                )));
            }
        }
    }
    Ok(())
}
