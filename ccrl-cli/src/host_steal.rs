//! How much of the machine's processor time its host took (steal time),
//! read from Linux's `/proc/stat`, so that a bench can say which of its
//! rounds a virtual machine's host disturbed.
//!
//! On a shared virtual machine the host may run another guest on one of
//! this guest's processors for seconds at a time. A one-thread variant
//! barely notices; a two-thread one waits for its second worker. A bench
//! that reports how much the host took in each round lets its reader keep
//! the quiet rounds apart from the disturbed ones instead of guessing.

/// The machine's processor time so far, summed over its processors, in
/// the kernel's clock ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CpuTimes {
    /// Time the host ran something else while this machine wanted to run.
    pub steal: u64,
    /// All time: user, nice, system, idle, I/O wait, interrupts and steal.
    pub total: u64,
}

impl CpuTimes {
    /// The machine's times now; `None` where `/proc/stat` cannot be read
    /// or parsed (not Linux, or a restricted container).
    pub fn now() -> Option<Self> {
        Self::parse(&std::fs::read_to_string("/proc/stat").ok()?)
    }

    /// The times in the aggregate `cpu` line of `/proc/stat`'s text.
    pub fn parse(stat: &str) -> Option<Self> {
        let line = stat.lines().find(|l| l.split_whitespace().next() == Some("cpu"))?;
        // user nice system idle iowait irq softirq steal; the guest times
        // that may follow are already counted in user and nice.
        let fields: Vec<u64> =
            line.split_whitespace().skip(1).take(8).map(str::parse).collect::<Result<_, _>>().ok()?;
        (fields.len() == 8).then(|| Self { steal: fields[7], total: fields.iter().sum() })
    }

    /// The share of the machine's processor time between `earlier` and
    /// `self` that the host took; `None` when no time passed or the
    /// counters went backwards.
    pub fn steal_share_since(&self, earlier: &Self) -> Option<f64> {
        let total = self.total.checked_sub(earlier.total).filter(|&t| t > 0)?;
        let steal = self.steal.checked_sub(earlier.steal)?;
        Some(steal as f64 / total as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STAT: &str = "cpu  6584408 0 434743 2812764 18507 0 7462 234132 0 0\n\
                        cpu0 3292204 0 217371 1406382 9253 0 3731 117066 0 0\n\
                        intr 1 2 3\n";

    #[test]
    fn the_aggregate_line_gives_steal_and_the_sum_of_the_first_eight_fields() {
        let t = CpuTimes::parse(STAT).unwrap();
        assert_eq!(t.steal, 234_132);
        assert_eq!(t.total, 6_584_408 + 434_743 + 2_812_764 + 18_507 + 7_462 + 234_132);
    }

    #[test]
    fn the_share_is_the_steal_gained_over_the_time_gained() {
        let a = CpuTimes { steal: 100, total: 1_000 };
        let b = CpuTimes { steal: 130, total: 1_200 };
        assert_eq!(b.steal_share_since(&a), Some(0.15));
        assert_eq!(a.steal_share_since(&a), None, "no time passed");
        assert_eq!(a.steal_share_since(&b), None, "counters went backwards");
    }

    #[test]
    fn text_without_a_whole_cpu_line_gives_nothing() {
        assert_eq!(CpuTimes::parse("cpu0 1 2 3 4 5 6 7 8\n"), None);
        assert_eq!(CpuTimes::parse("cpu 1 2 3 4 5 6 7\n"), None);
        assert_eq!(CpuTimes::parse("cpu 1 2 x 4 5 6 7 8\n"), None);
        assert_eq!(CpuTimes::parse(""), None);
    }
}
