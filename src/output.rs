//! Writing output files so that a failure never leaves a partial file behind and never
//! destroys what was there before.

use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` atomically: into a temporary file beside it, then renamed
/// over `path`. On any error the temporary file is removed and `path` is untouched.
/// See [`write_through`] for symbolic links, special files and descriptors.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> io::Result<()> {
    write_through(path, |tmp| {
        // `write_through` cleared the name: created exclusively, a link put there since
        // makes it fail instead of being followed.
        let mut file = std::fs::OpenOptions::new().write(true).create_new(true).open(tmp)?;
        if_dying_remove(tmp);
        file.write_all(bytes)?;
        file.sync_all()
    })
}

/// Lets `write` produce the file at a temporary path (same extension, for writers that
/// choose the format by it), then moves it to `path`. On any error the temporary file
/// is removed and `path` is untouched.
///
/// - A regular file (new or existing) is written beside its final place and renamed
///   over it. A symbolic link is followed: the file it points to is replaced, the link
///   stays. An existing file keeps its permissions.
/// - A special file (a pipe, a device such as `/dev/null`, a terminal) and an open
///   descriptor (`/dev/stdout`, `/dev/fd/N`, `/proc/self/fd/N`, whatever it refers to,
///   so that `>> log` appends) are written into, in append mode, from a finished
///   temporary file in a fresh private directory of the temp dir.
/// - A directory is refused, with nothing written.
pub fn write_through<E: From<io::Error>>(path: &Path, write: impl FnOnce(&Path) -> Result<(), E>) -> Result<(), E> {
    match resolve(path)? {
        Destination::Into(target) => {
            let (stem, extension) = parts(&target)?;
            // Not in the special file's directory (`/dev`), nor under a guessable name in
            // the shared temp dir, where a planted link would be followed.
            let (private, _pending) = Pending::private_dir()?;
            let tmp = private.join(format!("{stem}{extension}"));
            let result = write(&tmp).and_then(|()| {
                let mut into = std::fs::OpenOptions::new().append(true).open(&target)?;
                io::copy(&mut std::fs::File::open(&tmp)?, &mut into)?;
                into.flush()?;
                Ok(())
            });
            let _ = std::fs::remove_dir_all(&private);
            result
        }
        Destination::Over { target, existing } => {
            let tmp = temporary_beside(&target)?;
            clear(&tmp)?;
            let _pending = Pending::new(&tmp);
            let result = write(&tmp).and_then(|()| {
                if let Some(meta) = &existing {
                    std::fs::set_permissions(&tmp, meta.permissions())?;
                }
                std::fs::rename(&tmp, &target)?;
                Ok(())
            });
            if result.is_err() {
                let _ = std::fs::remove_file(&tmp);
            }
            result
        }
    }
}

/// The temporary files and directories of the writes under way, which a terminating
/// signal removes ([`remove_temporaries_on_signals`]).
static PENDING: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

/// Set by the signal watcher before it removes the listed paths: a file created after
/// that removal is removed by its writer ([`if_dying_remove`]).
static DYING: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// A temporary path listed in [`PENDING`] while it lives; dropped, it is taken off the
/// list (after the rename, or after its removal on an error).
struct Pending(PathBuf);

impl Pending {
    fn new(path: &Path) -> Pending {
        pending().push(path.to_owned());
        Pending(path.to_owned())
    }

    /// A new [`private_dir`], listed as it is created (under the list's lock, so that
    /// the watcher cannot run in between and leave it).
    fn private_dir() -> io::Result<(PathBuf, Pending)> {
        let mut list = pending();
        let dir = private_dir()?;
        list.push(dir.clone());
        Ok((dir.clone(), Pending(dir)))
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        let mut list = pending();
        if let Some(i) = list.iter().rposition(|p| *p == self.0) {
            list.remove(i);
        }
    }
}

/// The list, even if a thread panicked while holding it (it stays a list of paths).
fn pending() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    PENDING.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Called by a writer right after it creates the temporary file `path`: if the watcher
/// has begun its removal (which this file may have missed), removes the file and waits
/// for the end. Either the file was created before the watcher set [`DYING`], then the
/// watcher's removal (which comes after) finds it, or this check sees the flag.
fn if_dying_remove(path: &Path) {
    if DYING.load(std::sync::atomic::Ordering::SeqCst) {
        let _ = std::fs::remove_file(path);
        loop {
            std::thread::park();
        }
    }
}

/// From now on, SIGTERM, SIGINT or SIGHUP arriving during a write removes its temporary
/// file (or private directory) before the process ends, so that no partial file is left
/// beside `--out`; the process then ends by the signal, as it would have without this.
/// A write that is past its rename is not undone: the new file is whole.
///
/// A signal the process was started with ignored (SIGINT for a background job, SIGHUP
/// under `nohup`) stays ignored: that is read from `/proc/self/status`; where it cannot
/// be (not Linux), only SIGTERM is caught. A watcher thread does the work (no code runs
/// in the signal handler): it sets a "dying" flag, takes the list's lock (no write is
/// listed or unlisted after that), removes the listed paths, does so again a moment
/// later (for a directory a writer was filling), and re-raises the signal with its
/// default action. Not for `highway drive` in the terminal, which ends on these
/// signals by saving the drive (a drive from `--script` uses this).
#[cfg(unix)]
pub fn remove_temporaries_on_signals() -> io::Result<()> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let ignored = ignored_at_start();
    let caught: Vec<i32> = match ignored {
        Some(mask) => [SIGTERM, SIGINT, SIGHUP].into_iter().filter(|&s| mask >> (s - 1) & 1 == 0).collect(),
        None => vec![SIGTERM],
    };
    let mut signals = signal_hook::iterator::Signals::new(&caught)?;
    std::thread::Builder::new().name("signals".into()).spawn(move || {
        if let Some(signal) = signals.forever().next() {
            DYING.store(true, std::sync::atomic::Ordering::SeqCst);
            let list = pending();
            let remove = || {
                for path in list.iter() {
                    let _ = if path.is_dir() { std::fs::remove_dir_all(path) } else { std::fs::remove_file(path) };
                }
            };
            remove();
            std::thread::sleep(std::time::Duration::from_millis(20));
            remove();
            // For these three signals this resets the default action and raises the
            // signal, which ends the process (it aborts if it cannot); it does not return.
            let _ = signal_hook::low_level::emulate_default_handler(signal);
            std::process::exit(128 + signal);
        }
    })?;
    Ok(())
}

/// Without signals to catch, nothing to do.
#[cfg(not(unix))]
pub fn remove_temporaries_on_signals() -> io::Result<()> {
    Ok(())
}

/// The mask of the signals ignored when the process started (bit `n - 1` for signal
/// `n`), from the `SigIgn` line of `/proc/self/status`; `None` where that cannot be read.
#[cfg(unix)]
fn ignored_at_start() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status.lines().find_map(|l| l.strip_prefix("SigIgn:")).and_then(|m| u64::from_str_radix(m.trim(), 16).ok())
}

/// Removes whatever is at the temporary name `path` (a leftover of a crashed run with
/// the same process id, or a planted link, which is then not followed).
fn clear(path: &Path) -> io::Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    }
}

/// Where [`write_through`] puts a file.
enum Destination {
    /// A special file or a descriptor, written into in append mode.
    Into(PathBuf),
    /// A regular file (`existing`, if there is one, with its metadata) or a new one,
    /// replaced by a rename; `target` is the file itself, links followed.
    Over { target: PathBuf, existing: Option<std::fs::Metadata> },
}

fn resolve(path: &Path) -> io::Result<Destination> {
    let is_a_directory = || io::Error::new(io::ErrorKind::IsADirectory, "is a directory, expected a file name");
    if ends_with_separator(path) {
        let message = "names a directory (it ends with a separator), expected a file name";
        return Err(io::Error::new(io::ErrorKind::IsADirectory, message));
    }
    let descriptor = through_descriptor(path);
    // The kernel follows the links for `metadata` and `canonicalize`; a dangling link
    // is followed by hand.
    match std::fs::metadata(path) {
        Ok(meta) if meta.is_dir() => Err(is_a_directory()),
        Ok(meta) if meta.is_file() && !descriptor => {
            Ok(Destination::Over { target: std::fs::canonicalize(path)?, existing: Some(meta) })
        }
        Ok(_) => Ok(Destination::Into(path.to_owned())),
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            Ok(Destination::Over { target: resolve_links(path)?, existing: None })
        }
        Err(e) => Err(e),
    }
}

/// The file name's stem and its extension with the dot (`""` if none).
fn parts(target: &Path) -> io::Result<(String, String)> {
    let name = target.file_name().ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "not a file name"))?;
    let stem = target.file_stem().unwrap_or(name).to_string_lossy().into_owned();
    let extension = target.extension().map(|e| format!(".{}", e.to_string_lossy())).unwrap_or_default();
    Ok((stem, extension))
}

/// The temporary file beside `target` that is renamed over it: `.{stem}.tmp-{pid}{ext}`,
/// in the same directory (for the rename), with the process id (no other process
/// writes that name). See [`temporary_name`] for a long name.
fn temporary_beside(target: &Path) -> io::Result<PathBuf> {
    let (stem, extension) = parts(target)?;
    let name = target.file_name().unwrap_or_default();
    Ok(directory_of(target).join(temporary_name(name.len(), &stem, &extension, std::process::id())))
}

/// The longest temporary name taken as it is, in bytes: a file system that takes the
/// output's name (and names this long) takes the temporary one.
const SHORT_NAME: usize = 128;

/// `.{stem}.tmp-{pid}{extension}`, or, where that is longer than both `name_len` (the
/// bytes of the output's own name) and [`SHORT_NAME`], a name of that length, so that a
/// legal name (255 bytes on most file systems) gets a legal temporary name: the stem
/// is cut at a character boundary and followed by `~` and a hash of the whole name, so
/// that two long names with the same beginning get two temporary names; an extension
/// too long to keep (no writer chooses a format by one) is cut too.
fn temporary_name(name_len: usize, stem: &str, extension: &str, pid: u32) -> String {
    let tail = format!(".tmp-{pid}");
    let whole = format!(".{stem}{tail}{extension}");
    let limit = name_len.max(SHORT_NAME);
    if whole.len() <= limit {
        return whole;
    }
    let mark = {
        use std::hash::{Hash, Hasher};
        let mut hasher = std::hash::DefaultHasher::new();
        (stem, extension).hash(&mut hasher);
        format!("~{:08x}", hasher.finish() as u32)
    };
    // At most 1 + 9 + 15 bytes, well within `SHORT_NAME`.
    let fixed = 1 + mark.len() + tail.len();
    let extension = cut(extension, limit - fixed);
    let stem = cut(stem, limit - fixed - extension.len());
    format!(".{stem}{mark}{tail}{extension}")
}

/// The longest beginning of `text` of at most `bytes` bytes that ends at a character
/// boundary.
fn cut(text: &str, bytes: usize) -> &str {
    let mut end = bytes.min(text.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    &text[..end]
}

fn directory_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
        _ => PathBuf::from("."),
    }
}

/// Whether `path`, or a link on the way from it, names an open file descriptor
/// (`/dev/stdout`, `/dev/fd/1`, `/proc/self/fd/1`).
fn through_descriptor(path: &Path) -> bool {
    let names_descriptor = |p: &Path| {
        let text = p.to_string_lossy();
        matches!(&*text, "/dev/stdout" | "/dev/stderr" | "/dev/stdin")
            || text.starts_with("/dev/fd/")
            || (text.starts_with("/proc/") && text.contains("/fd/"))
    };
    let mut current = path.to_owned();
    for _ in 0..40 {
        if names_descriptor(&current) {
            return true;
        }
        let Ok(link) = std::fs::read_link(&current) else { return false };
        current = match current.parent() {
            Some(dir) if link.is_relative() => dir.join(link),
            _ => link,
        };
    }
    false
}

/// A new directory in the temp dir that only this user can enter; `create_dir` fails
/// on anything already there, a link included.
fn private_dir() -> io::Result<PathBuf> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    let mut builder = std::fs::DirBuilder::new();
    #[cfg(unix)]
    std::os::unix::fs::DirBuilderExt::mode(&mut builder, 0o700);
    for _ in 0..100 {
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!(".apprentice-{}-{nanos}-{n}", std::process::id()));
        match builder.create(&dir) {
            Ok(()) => return Ok(dir),
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(io::Error::new(io::ErrorKind::AlreadyExists, "no free name for a private temporary directory"))
}

/// Fails early, before the work (a two-minute drive, a plan), if `out` cannot be
/// written as [`write_through`] would write it: for a regular file, new or not, the
/// temporary file beside it must be creatable (it is created and removed again); a
/// special file or a descriptor is only resolved, not opened (opening a pipe would end
/// its reader's input). Nothing else is touched.
pub fn check_writable(out: &Path) -> Result<(), String> {
    let fail = |e: io::Error| format!("{}: {e}", out.display());
    match resolve(out).map_err(fail)? {
        // Not opened: opening a pipe for writing and closing it again would end its
        // reader's input before the real write.
        Destination::Into(_) => Ok(()),
        Destination::Over { target, .. } => {
            let dir = directory_of(&target);
            if !dir.is_dir() {
                return Err(format!("{}: directory {} does not exist", out.display(), dir.display()));
            }
            let tmp = temporary_beside(&target).map_err(fail)?;
            // The file that fails is the temporary one, not `out` (which may exist).
            let refused = |e: io::Error| format!("{}: cannot create a file in {} ({e})", out.display(), dir.display());
            clear(&tmp).map_err(refused)?;
            let _pending = Pending::new(&tmp);
            std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp).map_err(refused)?;
            if_dying_remove(&tmp);
            std::fs::remove_file(&tmp).map_err(refused)
        }
    }
}

/// Saves `bytes` as `name` in a new private directory of the temp dir (only this user
/// can enter it) and returns the file's path: where a finished drive goes when its
/// `--out` cannot be written at the end.
pub fn keep_in_temp(name: &str, bytes: &[u8]) -> io::Result<PathBuf> {
    let path = private_dir()?.join(name);
    let mut file = std::fs::File::create(&path)?;
    file.write_all(bytes)?;
    file.sync_all()?;
    Ok(path)
}

/// Fails if `out` is the file `input`: writing it would replace or append to the input it
/// was made from (a hard link would instead be split from the input, which cannot be
/// what was meant either). The same file through any path, symbolic or hard link, or
/// descriptor (`--mdp /dev/stdin --out /dev/stdin < mdp.json`, or `--out
/// /dev/stdout >> mdp.json`) is refused; a new file, another file, and a character
/// device (a terminal, `/dev/null`: `--mdp /dev/stdin --out /dev/stdout` at a terminal)
/// are not.
pub fn check_not_input(out: &Path, out_flag: &str, input: &Path, input_flag: &str) -> Result<(), String> {
    let same = match resolve(out) {
        Ok(Destination::Over { target, existing: Some(meta) }) => {
            std::fs::canonicalize(input).is_ok_and(|input_file| input_file == target) || same_file(&meta, input)
        }
        Ok(Destination::Into(target)) => std::fs::metadata(target).is_ok_and(|meta| same_file(&meta, input)),
        _ => false,
    };
    if same {
        return Err(format!(
            "{out_flag} {} is the file given to {input_flag} ({}): give another output file",
            out.display(),
            input.display()
        ));
    }
    Ok(())
}

/// Whether the file of `out` (its metadata, links followed) is the file at `input`,
/// links and descriptors followed: the same device and inode. A character device is
/// never: writing to it destroys nothing read from it.
#[cfg(unix)]
fn same_file(out: &std::fs::Metadata, input: &Path) -> bool {
    use std::os::unix::fs::{FileTypeExt, MetadataExt};
    !out.file_type().is_char_device()
        && std::fs::metadata(input).is_ok_and(|input| (input.dev(), input.ino()) == (out.dev(), out.ino()))
}

/// Without inodes, the paths alone are compared ([`check_not_input`]).
#[cfg(not(unix))]
fn same_file(_out: &std::fs::Metadata, _input: &Path) -> bool {
    false
}

/// `path` with its symbolic links followed to the file they point to, which does not
/// exist yet; `path` itself if it is not a link.
fn resolve_links(path: &Path) -> io::Result<PathBuf> {
    let mut target = path.to_owned();
    // As the kernel does (its limit is 40), give up on long chains and loops.
    for _ in 0..40 {
        match std::fs::symlink_metadata(&target) {
            Ok(meta) if meta.file_type().is_symlink() => {
                let link = std::fs::read_link(&target)?;
                target = match target.parent() {
                    Some(dir) if link.is_relative() => dir.join(link),
                    _ => link,
                };
            }
            _ => return Ok(target),
        }
    }
    Err(io::Error::new(io::ErrorKind::InvalidInput, "too many levels of symbolic links"))
}

fn ends_with_separator(path: &Path) -> bool {
    path.as_os_str().to_string_lossy().ends_with(std::path::MAIN_SEPARATOR)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An empty directory of the temp dir for one test.
    fn fresh_dir(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("apprentice-output-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn failures_leave_the_old_file() {
        let dir = fresh_dir("old");
        let path = dir.join("out.json");
        write_atomically(&path, b"first").unwrap();
        write_atomically(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        // A directory in the way: the rename fails, nothing is left behind.
        let blocked = dir.join("blocked");
        std::fs::create_dir_all(blocked.join("inner")).unwrap();
        assert!(write_atomically(&blocked, b"x").is_err());
        let leftovers = std::fs::read_dir(&dir)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().contains(".tmp-"));
        assert_eq!(leftovers.count(), 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn kept_files_are_private_and_checks_touch_nothing() {
        use std::os::unix::fs::PermissionsExt;
        let kept = keep_in_temp("drive.json", b"driven").unwrap();
        assert_eq!(std::fs::read(&kept).unwrap(), b"driven");
        let dir = kept.parent().unwrap();
        assert_eq!(std::fs::metadata(dir).unwrap().permissions().mode() & 0o777, 0o700);
        std::fs::remove_dir_all(dir).unwrap();
        // The probe leaves the directory as it was, an existing file included.
        let dir = fresh_dir("probe");
        std::fs::write(dir.join("old.json"), "old").unwrap();
        check_writable(&dir.join("old.json")).unwrap();
        check_writable(&dir.join("new.json")).unwrap();
        let names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, ["old.json"]);
        assert_eq!(std::fs::read_to_string(dir.join("old.json")).unwrap(), "old");
        assert!(check_writable(&dir.join("old.json/x")).is_err());
        assert!(check_writable(&dir).is_err());
        assert!(check_not_input(&dir.join("old.json"), "--out", &dir.join("old.json"), "--in").is_err());
        assert!(check_not_input(&dir.join("new.json"), "--out", &dir.join("old.json"), "--in").is_ok());
        // The input through a symbolic or a hard link, or through a descriptor, is refused;
        // a character device is not.
        std::os::unix::fs::symlink("old.json", dir.join("soft.json")).unwrap();
        assert!(check_not_input(&dir.join("soft.json"), "--out", &dir.join("old.json"), "--in").is_err());
        std::fs::hard_link(dir.join("old.json"), dir.join("hard.json")).unwrap();
        assert!(check_not_input(&dir.join("hard.json"), "--out", &dir.join("old.json"), "--in").is_err());
        assert!(check_not_input(&dir.join("old.json"), "--out", &dir.join("hard.json"), "--in").is_err());
        #[cfg(target_os = "linux")]
        {
            use std::os::fd::AsRawFd;
            let open = std::fs::File::open(dir.join("old.json")).unwrap();
            let through = PathBuf::from(format!("/proc/self/fd/{}", open.as_raw_fd()));
            assert!(check_not_input(&through, "--out", &dir.join("old.json"), "--in").is_err());
            assert!(check_not_input(&dir.join("old.json"), "--out", &through, "--in").is_err());
            assert!(check_not_input(&through, "--out", &dir.join("new.json"), "--in").is_ok());
        }
        assert!(check_not_input(Path::new("/dev/null"), "--out", Path::new("/dev/null"), "--in").is_ok());
        // A link planted at the temporary name is removed, not followed.
        std::fs::write(dir.join("victim"), "precious").unwrap();
        let planted = temporary_beside(&dir.join("x.json")).unwrap();
        std::os::unix::fs::symlink(dir.join("victim"), &planted).unwrap();
        check_writable(&dir.join("x.json")).unwrap();
        assert!(std::fs::symlink_metadata(&planted).is_err());
        std::os::unix::fs::symlink(dir.join("victim"), &planted).unwrap();
        write_atomically(&dir.join("x.json"), b"new").unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("victim")).unwrap(), "precious");
        assert_eq!(std::fs::read_to_string(dir.join("x.json")).unwrap(), "new");
        for name in ["soft.json", "hard.json", "victim", "x.json"] {
            std::fs::remove_file(dir.join(name)).unwrap();
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn temporary_names_fit_where_the_name_fits() {
        let pid = 4_194_304;
        // A short name is taken as it is.
        assert_eq!(temporary_name(8, "out", ".json", pid), ".out.tmp-4194304.json");
        // A long one is cut to its own length, keeps its extension, and two names with
        // the same beginning stay apart.
        for len in [SHORT_NAME + 1, 200, 255] {
            let stem = "a".repeat(len - 6);
            let (x, y) = (format!("{stem}x"), format!("{stem}y"));
            let (tx, ty) = (temporary_name(len, &x, ".json", pid), temporary_name(len, &y, ".json", pid));
            assert_eq!(tx.len(), len, "{tx}");
            assert!(tx.starts_with(".aaa") && tx.ends_with(".tmp-4194304.json"), "{tx}");
            assert_ne!(tx, ty);
        }
        // Cut at a character boundary (3-byte characters), whatever the length.
        for len in 240..=255 {
            let stem = "\u{20ac}".repeat((len - 5) / 3);
            let tmp = temporary_name(len, &stem, ".json", 7);
            assert!(tmp.len() <= len && tmp.len() + 2 >= len, "{len}: {}", tmp.len());
        }
        // An extension that is most of the name is cut too.
        let extension = format!(".{}", "e".repeat(250));
        let tmp = temporary_name(255, "a", &extension, pid);
        assert_eq!(tmp.len(), 255);
        assert!(tmp.starts_with(".~") && tmp.contains(".tmp-4194304.eee"), "{tmp}");
    }

    /// A 255-byte name, the longest most file systems take, is written: its temporary
    /// name is no longer.
    #[cfg(unix)]
    #[test]
    fn the_longest_names_are_written() {
        let dir = fresh_dir("long");
        let path = dir.join(format!("{}.json", "a".repeat(250)));
        check_writable(&path).unwrap();
        write_atomically(&path, b"long").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"long");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The probe must not open a pipe: its reader would see the end of its input.
    #[cfg(unix)]
    #[test]
    fn a_pipe_is_checked_without_being_opened() {
        let dir = fresh_dir("fifo");
        let fifo = dir.join("pipe");
        assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
        let (sender, receiver) = std::sync::mpsc::channel();
        let reader = fifo.clone();
        std::thread::spawn(move || sender.send(std::fs::read(&reader).unwrap()).unwrap());
        let writer = fifo.clone();
        std::thread::spawn(move || {
            check_writable(&writer).unwrap();
            write_atomically(&writer, b"all of it").unwrap();
        });
        let got = receiver.recv_timeout(std::time::Duration::from_secs(20)).expect("the reader got its input");
        assert_eq!(got, b"all of it");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn links_are_followed_modes_kept_and_special_files_written_into() {
        use std::os::unix::fs::{FileTypeExt, PermissionsExt, symlink};
        let dir = fresh_dir("links");
        // A link (relative, as `ln -s` makes them) to a file: the file changes, the link stays.
        let file = dir.join("target.json");
        std::fs::write(&file, "old").unwrap();
        std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o600)).unwrap();
        let link = dir.join("link.json");
        symlink("target.json", &link).unwrap();
        write_atomically(&link, b"new").unwrap();
        assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
        assert_eq!(std::fs::read(&file).unwrap(), b"new");
        assert_eq!(std::fs::metadata(&file).unwrap().permissions().mode() & 0o777, 0o600);
        // A dangling link: its target is created.
        let dangling = dir.join("dangling.json");
        symlink("later.json", &dangling).unwrap();
        write_atomically(&dangling, b"made").unwrap();
        assert_eq!(std::fs::read(dir.join("later.json")).unwrap(), b"made");
        // A loop of links is refused, and nothing is left behind.
        symlink("b.json", dir.join("a.json")).unwrap();
        symlink("a.json", dir.join("b.json")).unwrap();
        assert!(write_atomically(&dir.join("a.json"), b"x").is_err());
        // A device is written into, not replaced; a full one reports its error.
        write_atomically(Path::new("/dev/null"), b"gone").unwrap();
        assert!(std::fs::metadata("/dev/null").unwrap().file_type().is_char_device());
        if Path::new("/dev/full").exists() {
            assert!(write_atomically(Path::new("/dev/full"), b"x").is_err());
            assert!(!std::fs::metadata("/dev/full").unwrap().is_file());
        }
        // A directory, or a name ending in a separator, is refused.
        assert_eq!(write_atomically(&dir, b"x").unwrap_err().kind(), io::ErrorKind::IsADirectory);
        let slash = PathBuf::from(format!("{}/", file.display()));
        assert_eq!(write_atomically(&slash, b"x").unwrap_err().kind(), io::ErrorKind::IsADirectory);
        assert_eq!(std::fs::read(&file).unwrap(), b"new");
        let leftovers = std::fs::read_dir(&dir)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().contains(".tmp-"));
        assert_eq!(leftovers.count(), 0);
        // An open descriptor is written into, in append mode: a `>> log` keeps its lines.
        #[cfg(target_os = "linux")]
        {
            use std::os::fd::AsRawFd;
            let log = dir.join("log.txt");
            std::fs::write(&log, "line1\n").unwrap();
            let open = std::fs::OpenOptions::new().append(true).open(&log).unwrap();
            let through = PathBuf::from(format!("/proc/self/fd/{}", open.as_raw_fd()));
            write_atomically(&through, b"appended").unwrap();
            assert_eq!(std::fs::read(&log).unwrap(), b"line1\nappended");
            drop(open);
        }
        let in_dev = std::fs::read_dir("/dev").unwrap().filter(|e| {
            e.as_ref().unwrap().file_name().to_string_lossy().contains(&format!(".tmp-{}", std::process::id()))
        });
        assert_eq!(in_dev.count(), 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
