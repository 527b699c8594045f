//! The episode replay buffer (pymarl2's `ReplayBuffer`, `src/components/episode_buffer.py`):
//! a fixed number of whole episodes, the oldest overwritten when it is full, batches drawn
//! uniformly without replacement from a seeded [`Rng`].

use isa_core::rng::Rng;

use crate::error::{bail, Result};

/// One played episode, as the learner needs it. `len` steps: `len + 1` observations,
/// availabilities and states (the final ones included), `len` joint actions and rewards.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// Steps.
    pub len: usize,
    /// Every agent's observation at each of the `len + 1` time steps (time-major, then agent).
    pub obs: Vec<f32>,
    /// Every agent's availability (1.0 / 0.0 per action) at each time step.
    pub avail: Vec<f32>,
    /// The global state at each time step.
    pub state: Vec<f32>,
    /// Every agent's action at each of the `len` steps.
    pub actions: Vec<u8>,
    /// The team reward of each step.
    pub rewards: Vec<f32>,
    /// Whether the episode ended on a true terminal state (success or defeat), not a time-out.
    pub terminal: bool,
}

/// Whole episodes, at most `capacity`, the oldest replaced first.
#[derive(Debug, Clone)]
pub struct EpisodeBuffer {
    capacity: usize,
    episodes: Vec<Episode>,
    /// Where the next episode goes once the buffer is full (pymarl2's `buffer_index`).
    next: usize,
}

impl EpisodeBuffer {
    /// An empty buffer of `capacity` episodes (at least 1).
    pub fn new(capacity: usize) -> Result<Self> {
        if capacity == 0 {
            bail!("a replay buffer needs room for at least one episode");
        }
        Ok(EpisodeBuffer {
            capacity,
            episodes: Vec::new(),
            next: 0,
        })
    }

    /// Episodes held.
    pub fn len(&self) -> usize {
        self.episodes.len()
    }

    /// Whether no episode is held.
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }

    /// The capacity.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Adds `episode`, replacing the oldest one when the buffer is full.
    pub fn insert(&mut self, episode: Episode) {
        if self.episodes.len() < self.capacity {
            self.episodes.push(episode);
        } else {
            self.episodes[self.next] = episode;
        }
        self.next = (self.next + 1) % self.capacity;
    }

    /// Whether `batch` episodes can be drawn (pymarl2's `can_sample`).
    pub fn can_sample(&self, batch: usize) -> bool {
        self.episodes.len() >= batch
    }

    /// `batch` distinct episodes drawn uniformly (a partial Fisher-Yates shuffle of the
    /// indices, `batch` draws of `rng`), in the order drawn.
    pub fn sample(&self, batch: usize, rng: &mut Rng) -> Result<Vec<&Episode>> {
        if !self.can_sample(batch) {
            bail!(
                "a batch of {batch} episodes from a buffer holding {}",
                self.episodes.len()
            );
        }
        let mut idx: Vec<usize> = (0..self.episodes.len()).collect();
        for k in 0..batch {
            let j = k + rng.below((idx.len() - k) as u32) as usize;
            idx.swap(k, j);
        }
        Ok(idx[..batch].iter().map(|&i| &self.episodes[i]).collect())
    }

    /// The episodes, oldest first.
    pub fn oldest_first(&self) -> impl Iterator<Item = &Episode> {
        let split = if self.episodes.len() < self.capacity {
            0
        } else {
            self.next
        };
        self.episodes[split..].iter().chain(&self.episodes[..split])
    }

    /// The episodes in their slots and the slot the next one goes to (what a checkpoint
    /// saves: [`Self::from_slots`] gives back a buffer that draws the same batches).
    pub fn slots(&self) -> (&[Episode], usize) {
        (&self.episodes, self.next)
    }

    /// The buffer [`Self::slots`] described.
    pub fn from_slots(capacity: usize, episodes: Vec<Episode>, next: usize) -> Result<Self> {
        let full = episodes.len() == capacity;
        if episodes.len() > capacity || next >= capacity || (!full && next != episodes.len()) {
            bail!(
                "a replay buffer of {capacity} episodes cannot hold {} with its next slot {next}",
                episodes.len()
            );
        }
        Ok(EpisodeBuffer {
            capacity,
            episodes,
            next,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;

    fn episode(tag: usize) -> Episode {
        Episode {
            len: 1,
            obs: vec![tag as f32; 2],
            avail: vec![1.0; 2],
            state: vec![0.0; 2],
            actions: vec![0],
            rewards: vec![0.0],
            terminal: tag.is_multiple_of(2),
        }
    }

    #[test]
    fn the_buffer_follows_a_fifo_model() {
        let mut rng = Rng::new(3);
        for capacity in [1, 2, 5, 17] {
            let mut buffer = EpisodeBuffer::new(capacity).unwrap();
            let mut model: VecDeque<usize> = VecDeque::new();
            for tag in 0..200 {
                buffer.insert(episode(tag));
                model.push_back(tag);
                if model.len() > capacity {
                    model.pop_front();
                }
                let held: Vec<f32> = buffer.oldest_first().map(|e| e.obs[0]).collect();
                let want: Vec<f32> = model.iter().map(|&t| t as f32).collect();
                assert_eq!(held, want, "capacity {capacity} after {tag}");
                assert_eq!(buffer.len(), model.len());
                let (slots, next) = buffer.slots();
                let round = EpisodeBuffer::from_slots(capacity, slots.to_vec(), next).unwrap();
                let again: Vec<f32> = round.oldest_first().map(|e| e.obs[0]).collect();
                assert_eq!(again, want);
                let (mut r1, mut r2) = (Rng::new(tag as u64), Rng::new(tag as u64));
                let k = buffer.len();
                assert_eq!(
                    buffer.sample(k, &mut r1).unwrap(),
                    round.sample(k, &mut r2).unwrap()
                );
                if rng.below(4) == 0 {
                    let k = 1 + rng.below(model.len() as u32) as usize;
                    let drawn = buffer.sample(k, &mut rng).unwrap();
                    let mut tags: Vec<usize> = drawn.iter().map(|e| e.obs[0] as usize).collect();
                    assert!(tags.iter().all(|t| model.contains(t)));
                    tags.sort_unstable();
                    tags.dedup();
                    assert_eq!(tags.len(), k, "a batch holds an episode twice");
                }
            }
        }
    }

    #[test]
    fn sampling_is_uniform_and_seeded() {
        let mut buffer = EpisodeBuffer::new(10).unwrap();
        for tag in 0..25 {
            buffer.insert(episode(tag));
        }
        let mut counts = [0usize; 25];
        let mut rng = Rng::new(11);
        for _ in 0..10_000 {
            for e in buffer.sample(3, &mut rng).unwrap() {
                counts[e.obs[0] as usize] += 1;
            }
        }
        // Only the latest 10 are held, each drawn with probability 3/10 per batch.
        assert!(counts[..15].iter().all(|&c| c == 0));
        for &c in &counts[15..] {
            assert!((c as f64 - 3_000.0).abs() < 200.0, "{counts:?}");
        }
        let draw = |seed| {
            let mut r = Rng::new(seed);
            buffer
                .sample(4, &mut r)
                .unwrap()
                .iter()
                .map(|e| e.obs[0])
                .collect::<Vec<_>>()
        };
        assert_eq!(draw(5), draw(5));
        assert!(buffer.sample(11, &mut rng).is_err());
        assert!(EpisodeBuffer::new(0).is_err());
        assert!(EpisodeBuffer::from_slots(2, vec![episode(0)], 0).is_err());
        assert!(EpisodeBuffer::from_slots(2, vec![episode(0); 3], 0).is_err());
    }
}
