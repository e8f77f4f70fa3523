//! What the machine offers, read once at the edge: the memory available for
//! an operator's matrices and the CPU's model name (for run records).
//! Platform details (the environment override, Linux's /proc/meminfo and
//! /proc/cpuinfo) stay here, out of the numerical stages.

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

/// The CPU's model name: the first "model name" of /proc/cpuinfo on Linux
/// (x86; on other Linux machines the "Hardware" or "Model" line), else
/// `unknown`.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| cpu_model_name(&s))
        .unwrap_or_else(|| "unknown".into())
}

/// The CPU's name in a /proc/cpuinfo text: the first non-empty value of
/// "model name", else of "Hardware" or "Model" (ARM).
fn cpu_model_name(cpuinfo: &str) -> Option<String> {
    ["model name", "Hardware", "Model"].iter().find_map(|key| {
        cpuinfo.lines().find_map(|l| {
            let (k, v) = l.split_once(':')?;
            let v = v.trim();
            (k.trim() == *key && !v.is_empty()).then(|| v.to_string())
        })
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

    #[test]
    fn cpu_model_reads_the_first_model_name() {
        let text = "processor\t: 0\nvendor_id\t: GenuineIntel\nmodel\t\t: 85\nmodel name\t: Intel(R) Xeon(R) CPU @ 2.20GHz\n\nprocessor\t: 1\nmodel name\t: other\n";
        assert_eq!(
            cpu_model_name(text).as_deref(),
            Some("Intel(R) Xeon(R) CPU @ 2.20GHz")
        );
        let arm =
            "processor\t: 0\nBogoMIPS\t: 48.00\n\nHardware\t: BCM2835\nModel\t: Raspberry Pi 4\n";
        assert_eq!(cpu_model_name(arm).as_deref(), Some("BCM2835"));
        assert_eq!(cpu_model_name("processor : 0\n"), None);
    }
}
