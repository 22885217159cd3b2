//! Staleness of a message by its header stamp and the receiver's clock.
//!
//! Both clocks must share a time base: synchronised wall clocks (chrony/PTP) across the
//! robot's computers, or the simulator's clock in simulation. `max_future_ns` absorbs the
//! residual offset between them.

/// Why a message's stamp is not acceptable now.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Freshness {
    /// Older than the receiver accepts.
    #[error("stale: {age_ns} ns old")]
    Stale {
        /// How old, ns.
        age_ns: u64,
    },
    /// Stamped further ahead of the receiver's clock than it accepts.
    #[error("from the future: {ahead_ns} ns ahead")]
    Future {
        /// How far ahead, ns.
        ahead_ns: u64,
    },
}

impl Freshness {
    /// The diagnostics counter a receiver increments for this refusal.
    pub fn counter_name(&self) -> &'static str {
        match self {
            Freshness::Stale { .. } => crate::msg::diag::names::RX_STALE,
            Freshness::Future { .. } => crate::msg::diag::names::RX_FUTURE,
        }
    }
}

/// Accepts a stamp no more than `max_age_ns` behind and no more than `max_future_ns` ahead of
/// `now_ns` (bounds included).
pub fn freshness(
    header_stamp_ns: u64,
    now_ns: u64,
    max_age_ns: u64,
    max_future_ns: u64,
) -> Result<(), Freshness> {
    if header_stamp_ns <= now_ns {
        let age_ns = now_ns - header_stamp_ns;
        if age_ns > max_age_ns {
            return Err(Freshness::Stale { age_ns });
        }
    } else {
        let ahead_ns = header_stamp_ns - now_ns;
        if ahead_ns > max_future_ns {
            return Err(Freshness::Future { ahead_ns });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn classifies_by_age() {
        let now = 1_000 * MS;
        assert_eq!(freshness(now, now, 50 * MS, 5 * MS), Ok(()));
        assert_eq!(freshness(now - 50 * MS, now, 50 * MS, 5 * MS), Ok(()));
        assert_eq!(
            freshness(now - 51 * MS, now, 50 * MS, 5 * MS),
            Err(Freshness::Stale { age_ns: 51 * MS })
        );
        assert_eq!(freshness(now + 5 * MS, now, 50 * MS, 5 * MS), Ok(()));
        assert_eq!(
            freshness(now + 6 * MS, now, 50 * MS, 5 * MS),
            Err(Freshness::Future { ahead_ns: 6 * MS })
        );
        assert_eq!(Freshness::Stale { age_ns: 1 }.counter_name(), "rx.stale");
        assert_eq!(
            Freshness::Future { ahead_ns: 1 }.counter_name(),
            "rx.future"
        );
    }

    #[test]
    fn extremes_do_not_overflow() {
        assert!(matches!(
            freshness(0, u64::MAX, 10, 10),
            Err(Freshness::Stale { age_ns: u64::MAX })
        ));
        assert!(matches!(
            freshness(u64::MAX, 0, 10, 10),
            Err(Freshness::Future { ahead_ns: u64::MAX })
        ));
        assert_eq!(freshness(u64::MAX, u64::MAX, 0, 0), Ok(()));
    }
}
