//! What the machine offers, read once at the edge: the memory available for
//! an operator's matrices. Platform details (the environment override,
//! Linux's /proc/meminfo) stay here, out of the numerical stages.

/// Memory available for matrices, bytes: `NEUMANN_MEMORY_LIMIT` if set (a
/// whole number of bytes), else MemAvailable from /proc/meminfo, else 8 GiB
/// (a conservative guess where neither is readable).
pub fn available_memory() -> u128 {
    if let Some(v) = std::env::var("NEUMANN_MEMORY_LIMIT")
        .ok()
        .and_then(|s| s.trim().parse::<u128>().ok())
    {
        return v;
    }
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| mem_available_kib(&s))
        .map_or(8 << 30, |kib| kib * 1024)
}

/// The MemAvailable line of a /proc/meminfo text, in KiB.
fn mem_available_kib(meminfo: &str) -> Option<u128> {
    meminfo
        .lines()
        .find(|l| l.starts_with("MemAvailable:"))
        .and_then(|l| {
            l.split_whitespace()
                .nth(1)
                .and_then(|k| k.parse::<u128>().ok())
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mem_available_reads_the_kib_field() {
        let text = "MemTotal:       16000000 kB\nMemFree:  100 kB\nMemAvailable:    1234567 kB\n";
        assert_eq!(mem_available_kib(text), Some(1_234_567));
        assert_eq!(mem_available_kib("MemTotal: 5 kB\n"), None);
    }
}
