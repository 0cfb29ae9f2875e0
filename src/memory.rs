//! How much memory this process may use, so that work which cannot fit is refused with
//! a message naming it instead of an allocation aborting the process.

/// The least of the machine's memory (`MemTotal` of `/proc/meminfo`), the cgroup's
/// limit (`memory.max`, v2, or `memory.limit_in_bytes`, v1) and the process's
/// address-space limit (`ulimit -v`, from `/proc/self/limits`), in bytes. `None` where
/// none of them can be read (not Linux): then nothing is refused.
pub fn available() -> Option<f64> {
    let total = std::fs::read_to_string("/proc/meminfo").ok().and_then(|text| {
        let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
        let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kib * 1024.0)
    });
    let cgroup = ["/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"]
        .iter()
        .filter_map(|path| std::fs::read_to_string(path).ok()?.trim().parse::<f64>().ok())
        .reduce(f64::min);
    let address_space = std::fs::read_to_string("/proc/self/limits").ok().and_then(|text| {
        // "Max address space   <soft>   <hard>   bytes", the soft limit being the one
        // enforced; "unlimited" does not parse and means no limit.
        let line = text.lines().find(|l| l.starts_with("Max address space"))?;
        line.split_whitespace().nth(3)?.parse::<f64>().ok()
    });
    [total, cgroup, address_space].into_iter().flatten().reduce(f64::min)
}
