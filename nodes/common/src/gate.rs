//! Which episode a node follows: the learner's Start events, within a window, so that a
//! well-formed message for a foreign episode or an old policy is rejected, not obeyed.

/// The episode attempt a node is in, and the policy version it runs with.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EpisodeGate {
    current: Option<(u64, u64)>,
    version: Option<u64>,
}

/// What a Start event means to a node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartVerdict {
    /// A new attempt (of this or the next episode): reset and follow it.
    Follow,
    /// The attempt the node already follows (a re-send): nothing to do.
    Same,
    /// Neither this episode nor the next: rejected.
    Foreign,
}

impl EpisodeGate {
    /// A node that follows no episode yet (it accepts the first Start it sees).
    pub fn new() -> Self {
        Self::default()
    }

    /// Judges a Start of (episode, attempt) running policy `version`, and follows it if new.
    pub fn start(&mut self, episode: u64, attempt: u64, version: u64) -> StartVerdict {
        match self.current {
            Some(cur) if cur == (episode, attempt) => StartVerdict::Same,
            Some((e, _)) if episode != e && episode != e + 1 => StartVerdict::Foreign,
            _ => {
                self.current = Some((episode, attempt));
                self.version = Some(version);
                StartVerdict::Follow
            }
        }
    }

    /// Whether a message of (episode, attempt) belongs to the attempt the node follows.
    pub fn is_current(&self, episode: u64, attempt: u64) -> bool {
        self.current == Some((episode, attempt))
    }

    /// Whether a Shutdown naming `episode` (the one after the last) comes from this run.
    pub fn admits_shutdown(&self, episode: u64) -> bool {
        matches!(self.current, Some((e, _)) if episode == e || episode == e + 1)
    }

    /// Whether a policy of `version` can belong to this run: the current episode's or the next.
    pub fn admits_version(&self, version: u64) -> bool {
        self.version.is_none_or(|v| version == v || version == v + 1)
    }

    /// The episode and attempt followed.
    pub fn current(&self) -> Option<(u64, u64)> {
        self.current
    }

    /// The current episode's policy version.
    pub fn version(&self) -> Option<u64> {
        self.version
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gate_follows_this_and_the_next_episode_only() {
        let mut g = EpisodeGate::new();
        assert!(g.admits_version(77), "a fresh node takes any policy");
        assert!(!g.admits_shutdown(0), "a fresh node ignores Shutdown");
        assert_eq!(g.start(4, 100, 4), StartVerdict::Follow);
        assert_eq!(g.start(4, 100, 4), StartVerdict::Same);
        assert_eq!(g.start(4, 101, 4), StartVerdict::Follow, "a retry of the episode");
        assert!(g.is_current(4, 101) && !g.is_current(4, 100));
        assert_eq!(g.start(9, 1, 9), StartVerdict::Foreign);
        assert_eq!(g.start(3, 1, 3), StartVerdict::Foreign, "an older episode");
        assert_eq!(g.current(), Some((4, 101)));
        assert!(g.admits_version(4) && g.admits_version(5) && !g.admits_version(3) && !g.admits_version(6));
        assert_eq!(g.start(5, 7, 5), StartVerdict::Follow);
        assert!(g.admits_shutdown(6) && g.admits_shutdown(5) && !g.admits_shutdown(1_000_000));
    }
}
