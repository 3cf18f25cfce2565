//! Which sender an imported key takes samples from, and in what order: pure bookkeeping.
//!
//! One sender at a time per key: a second bridge publishing goals to the same robot would have
//! it jump between two people, so its samples are refused while the current sender is alive. A
//! sender silent for [`TAKEOVER_AFTER_NS`] (stopped, killed, its link down) gives way to the next
//! one, so a restarted peer's goals flow again without restarting this side. Within a sender,
//! a sequence number not above the last one is stale (never applied after a newer goal).

/// A new sender takes a key over once the current one has been silent this long.
pub const TAKEOVER_AFTER_NS: u64 = 1_000_000_000;

/// What to do with a received sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admit {
    /// Publish it. `lost`: samples of this sender missing since its previous one;
    /// `new_sender`: the first sample of a sender that now owns the key.
    Accept { lost: u64, new_sender: bool },
    /// Its sequence number is not above the last one accepted from its sender.
    Stale,
    /// Another sender owns the key and was heard from within [`TAKEOVER_AFTER_NS`].
    OtherSender { current: u64 },
}

#[derive(Debug, Clone, Copy)]
struct Current {
    sender_id: u64,
    last_sequence: u64,
    last_seen_ns: u64,
}

#[derive(Debug, Clone, Default)]
pub struct SenderGate {
    current: Option<Current>,
}

impl SenderGate {
    pub fn admit(&mut self, sender_id: u64, sequence: u64, now_ns: u64) -> Admit {
        match &mut self.current {
            Some(c) if c.sender_id == sender_id => {
                if sequence <= c.last_sequence {
                    return Admit::Stale;
                }
                let lost = sequence - c.last_sequence - 1;
                c.last_sequence = sequence;
                c.last_seen_ns = now_ns;
                Admit::Accept { lost, new_sender: false }
            }
            Some(c) if now_ns.saturating_sub(c.last_seen_ns) < TAKEOVER_AFTER_NS => {
                Admit::OtherSender { current: c.sender_id }
            }
            _ => {
                self.current = Some(Current { sender_id, last_sequence: sequence, last_seen_ns: now_ns });
                Admit::Accept { lost: 0, new_sender: true }
            }
        }
    }

    /// The sender that owns the key, if any.
    pub fn current_sender(&self) -> Option<u64> {
        self.current.map(|c| c.sender_id)
    }
}

/// Logs a repeated refusal once, then at most every `every_ns` with how many came meanwhile.
#[derive(Debug, Clone, Default)]
pub struct Throttle {
    last_ns: Option<u64>,
    suppressed: u64,
}

impl Throttle {
    /// Some(count of refusals since the last report, this one included) when it is time to report.
    pub fn due(&mut self, now_ns: u64, every_ns: u64) -> Option<u64> {
        self.suppressed += 1;
        match self.last_ns {
            Some(last) if now_ns.saturating_sub(last) < every_ns => None,
            _ => {
                self.last_ns = Some(now_ns);
                Some(std::mem::take(&mut self.suppressed))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn one_sender_in_order_counts_losses_and_refuses_stale_samples() {
        let mut g = SenderGate::default();
        assert_eq!(g.admit(7, 0, 0), Admit::Accept { lost: 0, new_sender: true });
        assert_eq!(g.admit(7, 1, MS), Admit::Accept { lost: 0, new_sender: false });
        assert_eq!(g.admit(7, 4, 2 * MS), Admit::Accept { lost: 2, new_sender: false });
        assert_eq!(g.admit(7, 4, 3 * MS), Admit::Stale);
        assert_eq!(g.admit(7, 2, 3 * MS), Admit::Stale);
        assert_eq!(g.current_sender(), Some(7));
    }

    #[test]
    fn a_second_sender_waits_until_the_first_falls_silent() {
        let mut g = SenderGate::default();
        g.admit(7, 0, 0);
        assert_eq!(g.admit(8, 0, 10 * MS), Admit::OtherSender { current: 7 });
        assert_eq!(g.admit(7, 1, 20 * MS), Admit::Accept { lost: 0, new_sender: false });
        // The first sender died (kill -9): silent for the takeover time, the restarted one owns
        // the key, numbering from 0 again.
        let later = 20 * MS + TAKEOVER_AFTER_NS;
        assert_eq!(g.admit(9, 0, later), Admit::Accept { lost: 0, new_sender: true });
        assert_eq!(g.current_sender(), Some(9));
        assert_eq!(g.admit(7, 2, later + MS), Admit::OtherSender { current: 9 });
    }

    #[test]
    fn throttled_reports_count_what_they_held_back() {
        let mut t = Throttle::default();
        assert_eq!(t.due(0, 100), Some(1));
        assert_eq!(t.due(10, 100), None);
        assert_eq!(t.due(20, 100), None);
        assert_eq!(t.due(150, 100), Some(3));
    }
}
