//! ISA's state across the phases: the visit counters and the goal buffer, and the rewards
//! they give (Equation (5)'s count bonus in phase B, Equation (4)'s credit in phase C).

use std::path::Path;

use isa_core::goal::{
    exploration_bonus, goal_filled, goal_reward, individual_goal, segment_distance,
};
use isa_core::goal_buffer::GoalBuffer;
use isa_core::rng::Rng;

use super::checkpoint::{Reader, Tensors};
use super::counts::{Counts, MAX_COUNTER_SHARDS};
use crate::config::{
    Ablation, Algo, SpecialBonus, SuccessCredit, TrainConfig, GOAL_CAPACITY, GOAL_DIMS,
    REFERENCE_SPECIAL_BONUS,
};
use crate::error::{bail, Context, Result};
use crate::scope::TeamScopes;

/// The goal buffer.
pub(super) type Goals = GoalBuffer<GOAL_CAPACITY, GOAL_DIMS>;

/// An episode's goal (phase C).
#[derive(Clone)]
pub(super) struct EpisodeGoal {
    /// Individual goal g_i, padded to G.
    pub(super) padded: Vec<Vec<f32>>,
    /// Proj_{D^c}(g).
    pub(super) common: Vec<f32>,
    /// Proj_{D^(i-c)}(g) per agent.
    pub(super) special: Vec<Vec<f32>>,
}

/// The ISA state shared by the phases.
pub(super) struct Isa<'a> {
    pub(super) cfg: &'a TrainConfig,
    scopes: &'a TeamScopes,
    common_counter: Counts,
    special_counters: Vec<Counts>,
    pub(super) goals: Box<Goals>,
    scratch: Vec<i32>,
    proj: Vec<f32>,
    /// The individual-goal ablation's achieved vectors of s and s' (padded as g_i).
    achieved: [Vec<f32>; 2],
    /// s' with one agent's goal segments written in (`success_credit = "reached"`).
    reached: Vec<f32>,
}

impl<'a> Isa<'a> {
    /// Empty visit counters and goal buffer for a state of `state_dim` values and `n` agents.
    pub(super) fn new(
        cfg: &'a TrainConfig,
        scopes: &'a TeamScopes,
        state_dim: usize,
        n: usize,
    ) -> Result<Self> {
        Ok(Isa {
            cfg,
            scopes,
            common_counter: Counts::new(MAX_COUNTER_SHARDS),
            special_counters: (0..n).map(|_| Counts::new(MAX_COUNTER_SHARDS)).collect(),
            goals: Box::new(Goals::new(state_dim)?),
            scratch: vec![0; state_dim.max(1)],
            proj: Vec::new(),
            achieved: [Vec::new(), Vec::new()],
            reached: Vec::new(),
        })
    }

    fn project(&mut self, dims: &isa_core::scope::DimSet, state: &[f32]) -> Result<usize> {
        self.proj.resize(state.len().max(1), 0.0);
        Ok(dims.project(state, &mut self.proj)?)
    }

    /// Each agent's training reward for the step `state` -> `next_state` under joint `actions`
    /// with team reward `team` (`success`: the step ended the episode in success): the
    /// baselines' (IPPO's, MAPPO's) team reward, else ISA's Equation (4) credit when the
    /// episode has a goal and its Equation (5) bonus when it has none.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn rewards(
        &mut self,
        state: &[f32],
        next_state: &[f32],
        goal: Option<&EpisodeGoal>,
        actions: &[usize],
        team: f32,
        success: bool,
        out: &mut [f32],
    ) -> Result<()> {
        match (self.cfg.algo, goal) {
            // The baselines: every agent's reward is the team's (MAPPO's shared reward).
            (Algo::Ippo | Algo::Mappo | Algo::Qmix, _) => {
                out.fill(team);
                Ok(())
            }
            (Algo::Isa, Some(goal)) => {
                let reached = success && self.cfg.success_credit == SuccessCredit::Reached;
                self.goal_rewards(state, next_state, goal, actions, team, reached, out)
            }
            (Algo::Isa, None) => self.exploration_rewards(next_state, actions, team, out),
        }
    }

    /// Counts the visit of `next_state` and returns each agent's Equation (5) bonus plus the
    /// weighted team reward ("w/o Eq. 5": the common term ungated).
    fn exploration_rewards(
        &mut self,
        next_state: &[f32],
        actions: &[usize],
        team: f32,
        out: &mut [f32],
    ) -> Result<()> {
        let scale = self.cfg.count_scale;
        let n = self.project(self.scopes.d_c(), next_state)?;
        let n_common = self
            .common_counter
            .observe(&self.proj[..n], scale, &mut self.scratch)
            .context("the common visit counter")?;
        for (i, r) in out.iter_mut().enumerate() {
            let dims = *self
                .scopes
                .d_special(i)
                .context("agent beyond the scopes")?;
            let n = self.project(&dims, next_state)?;
            let n_special = self.special_counters[i]
                .observe(&self.proj[..n], scale, &mut self.scratch)
                .with_context(|| format!("agent {i}'s visit counter"))?;
            let gate =
                self.cfg.ablation == Ablation::NoEq5 || self.scopes.touches_common(i, actions[i]);
            let mut bonus = exploration_bonus(n_common, n_special, gate, self.cfg.beta_1)?;
            if self.cfg.special_bonus == SpecialBonus::Reference {
                bonus.special = REFERENCE_SPECIAL_BONUS;
                bonus.total = bonus.common + bonus.special;
            }
            *r = bonus.with_team(team, self.cfg.team_reward_weight);
        }
        Ok(())
    }

    /// Each agent's Equation (4) credit plus the weighted team reward ("w/o Eq. 4": the common
    /// part ungated; "individual goal": the distance change on the whole g_i, ungated). With
    /// `reached` (a success step under `success_credit = "reached"`), each agent's credit as
    /// if s' held the goal's values on D^c and on the agent's D^(i-c) (its distances 0).
    #[allow(clippy::too_many_arguments)]
    fn goal_rewards(
        &mut self,
        state: &[f32],
        next_state: &[f32],
        goal: &EpisodeGoal,
        actions: &[usize],
        team: f32,
        reached: bool,
        out: &mut [f32],
    ) -> Result<()> {
        let mut filled = std::mem::take(&mut self.reached);
        for (i, r) in out.iter_mut().enumerate() {
            let next = if reached {
                let special = *self
                    .scopes
                    .d_special(i)
                    .context("agent beyond the scopes")?;
                filled.resize(next_state.len(), 0.0);
                goal_filled(
                    next_state,
                    self.scopes.d_c(),
                    &goal.common,
                    &special,
                    &goal.special[i],
                    &mut filled,
                )?;
                &filled[..]
            } else {
                next_state
            };
            *r = self.goal_reward_of(i, state, next, goal, actions, team)?;
        }
        self.reached = filled;
        Ok(())
    }

    /// Agent `i`'s Equation (4) credit (or its ablation's) plus the weighted team reward.
    fn goal_reward_of(
        &mut self,
        i: usize,
        state: &[f32],
        next_state: &[f32],
        goal: &EpisodeGoal,
        actions: &[usize],
        team: f32,
    ) -> Result<f32> {
        let special = self
            .scopes
            .d_special(i)
            .context("agent beyond the scopes")?;
        let credit = if self.scopes.is_dummy(i) {
            0.0
        } else if self.cfg.ablation == Ablation::IndividualGoal {
            let d_c = self.scopes.d_c();
            let g_i = &goal.padded[i];
            let lambda = self.cfg.hamming_lambda;
            let mut d = [0.0f32; 2];
            for (k, s) in [state, next_state].into_iter().enumerate() {
                let achieved = &mut self.achieved[k];
                achieved.resize(g_i.len(), 0.0);
                individual_goal(s, d_c, special, achieved)?;
                d[k] = segment_distance(achieved, g_i, lambda)?;
            }
            d[0] - d[1]
        } else {
            goal_reward(
                state,
                next_state,
                &goal.common,
                &goal.special[i],
                self.scopes.d_c(),
                special,
                self.cfg.ablation == Ablation::NoEq4 || self.scopes.touches_common(i, actions[i]),
                self.cfg.alpha_1,
                self.cfg.hamming_lambda,
            )?
            .total
        };
        Ok(credit + self.cfg.team_reward_weight * team)
    }

    pub(super) fn draw_goal(&self, rng: &mut Rng, goal_len: usize) -> Result<EpisodeGoal> {
        let g = self.goals.sample(rng).context("the goal buffer is empty")?;
        let n = self.scopes.n_agents();
        let mut padded = vec![vec![0.0f32; goal_len]; n];
        let mut special = Vec::with_capacity(n);
        let mut proj = vec![0.0f32; g.len().max(1)];
        let k = self.scopes.d_c().project(g, &mut proj)?;
        let common = proj[..k].to_vec();
        for (i, slot) in padded.iter_mut().enumerate() {
            let d_s = self
                .scopes
                .d_special(i)
                .context("agent beyond the scopes")?;
            individual_goal(g, self.scopes.d_c(), d_s, slot)?;
            let k = d_s.project(g, &mut proj)?;
            special.push(proj[..k].to_vec());
        }
        Ok(EpisodeGoal {
            padded,
            common,
            special,
        })
    }

    /// Writes the goal buffer, oldest first, as JSON (one array of state values per goal).
    pub(super) fn write_goals(&self, path: &Path) -> Result<()> {
        let goals: Vec<Vec<f32>> = self.goals.iter().map(|g| g.to_vec()).collect();
        crate::atomic::write_json(path, &goals)
    }

    /// Puts the goal buffer (`goals`, `(len, state dims)`, oldest first) and the visit
    /// counters (`counter.common`, `counter.special.<i>`) into `t`.
    pub(super) fn save(&self, t: &mut Tensors) {
        let goals: Vec<f32> = self.goals.iter().flatten().copied().collect();
        t.f32("goals", vec![self.goals.len(), self.goals.dims()], &goals);
        self.common_counter.save(t, "counter.common");
        for (i, c) in self.special_counters.iter().enumerate() {
            c.save(t, &format!("counter.special.{i}"));
        }
    }

    /// Replaces the goal buffer and the counters by what [`Isa::save`] put into a checkpoint.
    pub(super) fn restore(&mut self, r: &Reader<'_>) -> Result<()> {
        let dims = self.goals.dims();
        let goals = r.f32_flat("goals")?;
        if dims == 0 || goals.len() % dims != 0 {
            bail!("the checkpoint's goal buffer does not hold states of {dims} values");
        }
        self.goals.clear();
        for g in goals.chunks_exact(dims) {
            match self.goals.insert(g) {
                Ok(isa_core::goal_buffer::Inserted::New) => {}
                other => bail!("the checkpoint's goal buffer does not restore ({other:?})"),
            }
        }
        self.common_counter.restore(r, "counter.common")?;
        let n = self.special_counters.len();
        for (i, c) in self.special_counters.iter_mut().enumerate() {
            c.restore(r, &format!("counter.special.{i}"))?;
        }
        if r.has(&format!("counter.special.{n}.hashes")) {
            bail!("the checkpoint has visit counters for more than {n} agents");
        }
        Ok(())
    }
}

impl EpisodeGoal {
    /// Puts the goal into `t` as `PREFIX.padded` (`(agents, goal_len)`), `PREFIX.common` and
    /// `PREFIX.special.<i>`.
    pub(super) fn save(&self, t: &mut Tensors, prefix: &str, goal_len: usize) {
        let flat: Vec<f32> = self.padded.iter().flatten().copied().collect();
        t.f32(
            format!("{prefix}.padded"),
            vec![self.padded.len(), goal_len],
            &flat,
        );
        t.f32_flat(format!("{prefix}.common"), &self.common);
        for (i, sp) in self.special.iter().enumerate() {
            t.f32_flat(format!("{prefix}.special.{i}"), sp);
        }
    }

    /// The goal of `n` agents [`EpisodeGoal::save`] put under `prefix`.
    pub(super) fn restore(r: &Reader<'_>, prefix: &str, n: usize, goal_len: usize) -> Result<Self> {
        let padded = r.f32(&format!("{prefix}.padded"), &[n, goal_len])?;
        Ok(EpisodeGoal {
            padded: padded.chunks(goal_len.max(1)).map(|c| c.to_vec()).collect(),
            common: r.f32_flat(&format!("{prefix}.common"))?,
            special: (0..n)
                .map(|i| r.f32_flat(&format!("{prefix}.special.{i}")))
                .collect::<Result<_>>()?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use isa_core::task::TaskId;

    /// Two agents, three dims: D^c = {0}, D^(0-c) = {1}, D^(1-c) = {2}. Agent 0's action 1
    /// moves dims 0 and 1 (it touches D^c), its action 0 only dim 1; agent 1's action 0 moves
    /// dims 0 and 2.
    fn scopes() -> TeamScopes {
        #[rustfmt::skip]
        let scores = [
            0.0, 1.0, 0.0, /* agent 0, action 0 */ 1.0, 1.0, 0.0, /* action 1 */
            1.0, 0.0, 1.0, /* agent 1, action 0 */ 0.0, 0.0, 0.0, /* action 1 */
        ];
        TeamScopes::from_scores(2, 2, 3, &scores, 0.5).unwrap()
    }

    fn config(algo: Algo, ablation: Ablation) -> TrainConfig {
        TrainConfig {
            algo,
            ablation,
            alpha_1: 0.5,
            beta_1: 0.2,
            team_reward_weight: 1.0,
            hamming_lambda: 0.0,
            ..TrainConfig::preset(TaskId::Navigation)
        }
    }

    /// Agent 0 stays out of D^c (action 0), agent 1 moves it (action 0); team reward 0.25.
    fn rewards(algo: Algo, ablation: Ablation, with_goal: bool) -> [f32; 2] {
        let (cfg, scopes) = (config(algo, ablation), scopes());
        assert_eq!(scopes.d_c().iter().collect::<Vec<_>>(), [0]);
        let mut isa = Isa::new(&cfg, &scopes, 3, 2).unwrap();
        let g = [1.0, 2.0, 3.0];
        isa.goals.insert(&g).unwrap();
        let goal = isa.draw_goal(&mut Rng::new(0), scopes.goal_len()).unwrap();
        let (s, s_next) = ([0.0, 0.0, 0.0], [1.0, 1.0, 0.0]);
        let mut out = [0.0; 2];
        isa.rewards(
            &s,
            &s_next,
            with_goal.then_some(&goal),
            &[0, 0],
            0.25,
            false,
            &mut out,
        )
        .unwrap();
        out
    }

    fn close(a: [f32; 2], b: [f32; 2]) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6)
    }

    #[test]
    fn goal_rewards_of_each_method() {
        // Agent 0: R^(0-c) = |0-2| - |1-2| = 1, gated (its action misses D^c): 0.5 * 1.
        // Agent 1: R^c = |0-1| - |1-1| = 1, R^(1-c) = |0-3| - |0-3| = 0: 1 + 0.
        // Both get the team term 0.25.
        let isa = rewards(Algo::Isa, Ablation::None, true);
        assert!(close(isa, [0.75, 1.25]), "{isa:?}");
        // w/o Eq. 4: agent 0's common part counts too.
        let no_eq4 = rewards(Algo::Isa, Ablation::NoEq4, true);
        assert!(close(no_eq4, [1.75, 1.25]), "{no_eq4:?}");
        // Individual goal: agent 0, |(0,0) - (1,2)| - |(1,1) - (1,2)| = sqrt 5 - 1, no alpha_1;
        // agent 1, |(0,0) - (1,3)| - |(1,0) - (1,3)| = sqrt 10 - 3.
        let whole = rewards(Algo::Isa, Ablation::IndividualGoal, true);
        let expected = [5f32.sqrt() - 1.0 + 0.25, 10f32.sqrt() - 3.0 + 0.25];
        assert!(close(whole, expected), "{whole:?} vs {expected:?}");
        // IPPO: the team reward alone, whatever the phase.
        assert_eq!(rewards(Algo::Ippo, Ablation::None, true), [0.25, 0.25]);
        assert_eq!(rewards(Algo::Ippo, Ablation::None, false), [0.25, 0.25]);
        assert_eq!(rewards(Algo::Mappo, Ablation::None, true), [0.25, 0.25]);
        assert_eq!(rewards(Algo::Mappo, Ablation::None, false), [0.25, 0.25]);
    }

    #[test]
    fn exploration_bonus_of_each_method() {
        // First visits: every count is 1. Agent 0 misses D^c: beta_1 only; agent 1: 1 + beta_1.
        let isa = rewards(Algo::Isa, Ablation::None, false);
        assert!(close(isa, [0.2 + 0.25, 1.2 + 0.25]), "{isa:?}");
        let no_eq5 = rewards(Algo::Isa, Ablation::NoEq5, false);
        assert!(close(no_eq5, [1.2 + 0.25, 1.2 + 0.25]), "{no_eq5:?}");
        // Eq. 4's ablations leave the exploration bonus alone, and Eq. 5's the goal reward.
        assert_eq!(rewards(Algo::Isa, Ablation::NoEq4, false), isa);
        assert_eq!(
            rewards(Algo::Isa, Ablation::NoEq5, true),
            rewards(Algo::Isa, Ablation::None, true)
        );
    }

    #[test]
    fn a_reached_success_pays_the_whole_distance_left_and_other_steps_as_before() {
        let scopes = scopes();
        let credit = |success_credit, success| {
            let cfg = TrainConfig {
                success_credit,
                ..config(Algo::Isa, Ablation::None)
            };
            let mut isa = Isa::new(&cfg, &scopes, 3, 2).unwrap();
            isa.goals.insert(&[1.0, 2.0, 3.0]).unwrap();
            let goal = isa.draw_goal(&mut Rng::new(0), scopes.goal_len()).unwrap();
            let mut out = [0.0; 2];
            isa.rewards(
                &[0.0; 3],
                &[1.0, 1.0, 0.0],
                Some(&goal),
                &[0, 0],
                0.25,
                success,
                &mut out,
            )
            .unwrap();
            out
        };
        // As measured (goal_rewards_of_each_method): [0.75, 1.25], success or not.
        let measured = credit(SuccessCredit::Distance, true);
        assert!(close(measured, [0.75, 1.25]), "{measured:?}");
        assert_eq!(credit(SuccessCredit::Reached, false), measured);
        // Reached: s' counts as the goal. Agent 0 (gated): 0.5 * (|0-2| - 0) = 1; agent 1:
        // (|0-1| - 0) + 0.5 * (|0-3| - 0) = 2.5. Both + 0.25.
        let reached = credit(SuccessCredit::Reached, true);
        assert!(close(reached, [1.25, 2.75]), "{reached:?}");
    }

    #[test]
    fn the_reference_special_term_is_a_constant_and_the_common_term_is_untouched() {
        let scopes = scopes();
        let bonuses = |special_bonus| {
            let cfg = TrainConfig {
                special_bonus,
                ..config(Algo::Isa, Ablation::None)
            };
            let mut isa = Isa::new(&cfg, &scopes, 3, 2).unwrap();
            // The same s' three times: counts 1, 2, 3 (team reward 0).
            (0..3)
                .map(|_| {
                    let mut out = [0.0; 2];
                    isa.rewards(
                        &[0.0; 3],
                        &[1.0, 1.0, 0.0],
                        None,
                        &[0, 0],
                        0.0,
                        false,
                        &mut out,
                    )
                    .unwrap();
                    out
                })
                .collect::<Vec<_>>()
        };
        let (count, reference) = (
            bonuses(SpecialBonus::Count),
            bonuses(SpecialBonus::Reference),
        );
        for (k, (c, r)) in count.iter().zip(&reference).enumerate() {
            let n = (k + 1) as f32;
            // Agent 0 misses D^c: its special term alone; agent 1 adds 1/sqrt(N^c).
            assert!(
                close(*c, [0.2 / n.sqrt(), 1.0 / n.sqrt() + 0.2 / n.sqrt()]),
                "{c:?}"
            );
            assert!(close(*r, [0.4, 1.0 / n.sqrt() + 0.4]), "{r:?}");
        }
    }
}
