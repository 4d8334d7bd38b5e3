//! What a batch of work will allocate, checked before it does: a rollout
//! or an evaluation too large for the machine fails with a message naming
//! the sizes to lower, instead of aborting on a failed allocation.

use crate::{Error, Result};

/// Bytes in a GiB, for messages.
const GIB: f64 = (1u64 << 30) as f64;

/// Share of the available memory a single allocation plan may take: the
/// rest is left to the process's other buffers and to the machine.
const USABLE_SHARE: f64 = 0.9;

/// The memory the operating system reports as available to new
/// allocations (`MemAvailable` of `/proc/meminfo`), or `None` where it
/// cannot be read.
pub fn available_bytes() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024.0)
}

/// Checks that `bytes` (the estimate of what `what` allocates) fits in the
/// available memory; the error names `fields`, the sizes that would lower it.
pub fn check_fits(what: &str, bytes: f64, fields: &str) -> Result<()> {
    // Beyond what an address space can hold, no machine fits it.
    let limit = available_bytes().map_or(isize::MAX as f64, |a| a * USABLE_SHARE);
    if bytes.is_finite() && bytes <= limit {
        return Ok(());
    }
    Err(Error::out_of_range(
        what,
        format!(
            "needs about {:.3} GiB of memory, more than the {:.3} GiB this machine can give it; lower {fields}",
            bytes / GIB,
            limit / GIB
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_plans_fit_and_absurd_ones_are_refused_with_the_fields_to_lower() {
        check_fits("rollout", 1e6, "trajectories").unwrap();
        let err = check_fits("rollout", 1e18, "trajectories (M) or horizon (N)").unwrap_err().to_string();
        assert!(err.contains("rollout") && err.contains("GiB") && err.contains("trajectories (M)"), "{err}");
        assert!(check_fits("rollout", f64::INFINITY, "M").is_err());
    }
}
