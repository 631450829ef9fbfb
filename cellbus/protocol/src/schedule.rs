//! The auction schedule: which control ticks start an auction round and which lie in the
//! actuation window. It is part of the protocol: the world holds the auction barrier on the
//! same ticks on which the robots bid, so both sides derive it from the same T_a, T_c and
//! control period with this one rule.

/// The auction period and actuation window in whole control ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    /// Control ticks per auction period, T_a / control period.
    pub ticks_per_auction: u64,
    /// Control ticks at the start of each period in which the robot may actuate.
    pub active_ticks: u64,
    /// `u64::MAX / ticks_per_auction + 1`: dividing a tick by the period is one
    /// multiplication (`split`), not a hardware division every robot makes several times a
    /// tick.
    inverse: u64,
}

/// Why T_a and T_c do not fit the control period.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScheduleError {
    /// T_a is not a whole number of at least two control periods.
    #[error("T_a = {t_a} is not a whole number of at least two control periods of {control_dt}")]
    AuctionPeriod { t_a: f64, control_dt: f64 },
    /// T_c is negative, not finite, or larger than T_a.
    #[error("T_c = {t_c} must lie in [0, T_a = {t_a}]")]
    ActuationWindow { t_c: f64, t_a: f64 },
}

impl Schedule {
    /// The schedule for a control period of `control_dt` time units.
    pub fn new(t_a: f64, t_c: f64, control_dt: f64) -> Result<Schedule, ScheduleError> {
        let ticks = t_a / control_dt;
        let whole = ticks.round();
        // At least two ticks: a round is decided at the tick after its auction, and the robots'
        // cell buses hand over at the tick after that (`cellbus::ipc::cell`).
        if !ticks.is_finite() || whole < 2.0 || (ticks - whole).abs() > 1e-6 * whole.max(1.0) {
            return Err(ScheduleError::AuctionPeriod { t_a, control_dt });
        }
        if !t_c.is_finite() || t_c < 0.0 || t_c > t_a {
            return Err(ScheduleError::ActuationWindow { t_c, t_a });
        }
        let ticks_per_auction = whole as u64;
        let active_ticks = ((t_c / control_dt).round() as u64).min(ticks_per_auction);
        Ok(Schedule::of(ticks_per_auction, active_ticks))
    }

    /// The schedule of `ticks_per_auction` ticks per period (at least 1) of which the first
    /// `active_ticks` actuate.
    pub const fn of(ticks_per_auction: u64, active_ticks: u64) -> Schedule {
        let ticks_per_auction = if ticks_per_auction == 0 { 1 } else { ticks_per_auction };
        Schedule { ticks_per_auction, active_ticks, inverse: (u64::MAX / ticks_per_auction).wrapping_add(1) }
    }

    /// `(tick / ticks_per_auction, tick % ticks_per_auction)`. Below 2^32 (a run of 13 years
    /// at a 0.1 s control period) it is Lemire, Kaser and Kurz's exact division by a
    /// multiplication ("Faster remainder by direct computation", 2019); beyond, the plain
    /// division.
    pub fn split(&self, tick: u64) -> (u64, u64) {
        let d = self.ticks_per_auction;
        if tick >> 32 == 0 && d >> 32 == 0 && d > 1 {
            let q = ((u128::from(self.inverse) * u128::from(tick)) >> 64) as u64;
            (q, tick - q * d)
        } else {
            (tick / d, tick % d)
        }
    }

    /// Whether `tick` starts an auction round.
    pub fn is_auction(&self, tick: u64) -> bool {
        self.split(tick).1 == 0
    }

    /// The auction round that `tick` belongs to.
    pub fn round(&self, tick: u64) -> u64 {
        self.split(tick).0
    }

    /// Whether `tick` lies in the actuation window, the first T_c of its auction period.
    pub fn is_active(&self, tick: u64) -> bool {
        self.split(tick).1 < self.active_ticks
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_counts_whole_control_periods() {
        let s = Schedule::new(10.0, 8.0, 0.1).expect("fits");
        assert_eq!(s, Schedule::of(100, 80));
        assert_eq!((s.ticks_per_auction, s.active_ticks), (100, 80));
        assert!(s.is_auction(0) && s.is_auction(200) && !s.is_auction(150));
        assert!(s.is_active(279) && !s.is_active(280) && s.is_active(300));
        assert_eq!(s.round(250), 2);
    }

    #[test]
    fn the_division_by_multiplication_is_the_division() {
        let ticks = (0..5000u64).chain([u64::from(u32::MAX) - 1, u64::from(u32::MAX), 1 << 32, (1 << 32) + 7, u64::MAX]);
        let ticks: Vec<u64> = ticks.collect();
        for d in (1..400u64).chain([997, 1 << 20, (1 << 20) + 1, u64::from(u32::MAX), 1 << 32, u64::MAX]) {
            let s = Schedule::of(d, d / 2);
            for &t in &ticks {
                assert_eq!(s.split(t), (t / d, t % d), "tick {t} / {d}");
                let t = t.wrapping_mul(2_654_435_761) >> 32;
                assert_eq!(s.split(t), (t / d, t % d), "tick {t} / {d}");
            }
        }
    }

    #[test]
    fn schedule_rejects_periods_that_do_not_fit() {
        assert!(matches!(Schedule::new(10.05, 8.0, 0.1), Err(ScheduleError::AuctionPeriod { .. })));
        assert!(matches!(Schedule::new(0.0, 0.0, 0.1), Err(ScheduleError::AuctionPeriod { .. })));
        assert!(matches!(Schedule::new(0.1, 0.0, 0.1), Err(ScheduleError::AuctionPeriod { .. })));
        assert!(Schedule::new(0.2, 0.1, 0.1).is_ok());
        assert!(matches!(Schedule::new(10.0, 11.0, 0.1), Err(ScheduleError::ActuationWindow { .. })));
        assert!(matches!(Schedule::new(10.0, f64::NAN, 0.1), Err(ScheduleError::ActuationWindow { .. })));
    }
}
