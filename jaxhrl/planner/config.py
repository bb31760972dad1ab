"""Configs of the planner programs: training the DQN planner, and evaluating a fixed planner
(bot oracle, LLM, human) that needs no training."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import ClassVar, Literal

from jaxhrl.nets.planner import PlannerNetConfig
from jaxhrl.planner import dqn
from jaxhrl.skills.frozen import DEFAULT_SKILLS_DIR
from jaxhrl.teachers.cache import LLMConfig


PRIOR_ADVICE = ("prior", "prior-select", "tiebreak", "tiebreak-select")  # the --advice modes that hear the teacher through a prior
TIEBREAK_ADVICE = ("tiebreak", "tiebreak-select")  # the modes whose Q-values learn by TD alone, the prior beside them
SELECT_ADVICE = ("select", "prior-select", "tiebreak-select")  # the modes where a head selector picks who plays


@dataclasses.dataclass(frozen=True)
class PlannerTrainConfig:
    # What a run saved before these options existed ran with (their defaults changed when they
    # came): a config.json without them is read with these values, so old runs load and resume.
    KEYS_ADDED: ClassVar[dict] = {"mask_achieved": False, "net.head": "flat", "dqn.margin_weight": 0.0,
                                  "skill_temperature": 1.0, "advice": "direct",
                                  "tiebreak_budget": 0.0, "dqn.clip_each_network": False,
                                  "tiebreak_relative": False, "select_imitation": False,
                                  "imitation_plays": True}
    # Options that no default and no result used, removed; runs saved with them still load.
    KEYS_REMOVED: ClassVar[dict] = {"label_lag_s": -1.0, "dqn.target_period": 0}

    run_dir: pathlib.Path = pathlib.Path("runs/planner")
    """Output folder: metrics.jsonl, tensorboard/, checkpoints/, replay/, config.json and (teacher llm)
    the label cache llm_labels.sqlite."""
    env: str = "BabyAI-GoToImpUnlock-v0"
    """Level (any BabyAI level, any grid size)."""
    teacher: Literal["llm", "bot", "mission", "none"] = "llm"
    """Who labels planner states: the LLM, the BabyAI-bot oracle, the mission's own goal in every
    state (a consistently wrong teacher, as the embedded LLM is, at no LLM cost), nobody."""
    frames: int = 200_000
    """Environment frames to train for (every frame a skill executes counts)."""
    seed: int = 1
    num_envs: int = 16
    """Envs stepped in parallel (each runs its own option)."""
    max_option_frames: int = 64
    """Frames after which an option that has not reached its subgoal is ended."""
    gamma: float = 0.99
    """Discount per frame (an option of k frames discounts by gamma^k)."""
    mask_absent: bool = True
    """Never choose goals naming an object or door that is not in the grid."""
    mask_achieved: bool = True
    """Never choose a subgoal that already holds (its option would end after one frame): a
    planner over skills that reach their subgoals reliably otherwise learns to spend the
    episode on such options."""
    bonus: float = 0.1
    """lambda: the agreement bonus is lambda * mean(skill, colour, type match), env rewards <= 1."""
    bonus_anneal_frames: int = 0
    """If > 0, lambda decays linearly to 0 over this many frames; with --advice tiebreak the
    tiebreak's delta does, after which the planner is the DQN's own greedy policy (the prior no
    longer decides, in training or evaluation) and the teacher is no longer asked."""
    anneal_margin: bool = False
    """With --bonus-anneal-frames, the margin loss's weight decays with lambda, so the teacher's
    whole influence ends there and the DQN finishes on the environment's reward alone, with no
    more queries sent (otherwise the margin loss keeps the labelled states' Q-values on the labels
    to the end of the run)."""
    literal_bonus: bool = False
    """The paper's variant: compare the label with the DQN's current greedy choice for the sampled
    state instead of the transition's taken choice."""
    query_interval: int = 160
    """At most one new teacher query per this many frames of each env (the paper's query interval)."""
    label_lag_frames: int = -1
    """Bounded lag: once an env's queried decision state has gone this many of its frames
    without a label, training waits for that label (0: wait at once, the paper's synchronous
    querying; -1: never wait). With --query-interval 1 every decision is labelled."""
    bot_accuracy: float = 1.0
    """--teacher bot: the probability of the oracle's label; otherwise a uniformly random goal
    naming an object on the grid (seeded by --seed and the state, so runs repeat)."""
    explore_advice: float = 0.0
    """Probability that an exploratory (epsilon) choice is drawn from the advisor's softmax
    instead of uniformly: the advisor is a second network of the planner's architecture that
    learns to predict the teacher's labels (`planner/advice.py`), so the teacher steers which
    choices get tried without entering the Q-values; with --bonus 0 --dqn.margin-weight 0 it
    does nothing else. 0: no advisor. Needs a teacher."""
    advice: Literal["direct", "q-filter", "select", "prior", "prior-select", "tiebreak", "tiebreak-select"] = "tiebreak-select"
    """How the labels reach the DQN (with --teacher none the default is pure DQN; the other modes
    need a teacher).
    direct (the paper's): the bonus and the margin loss on every labelled transition, which lock
    the DQN on a teacher that is wrong the same way in every state. q-filter: only where a critic trained on the environment's reward alone rates the
    label within --filter-delta of its best choice (`planner/qfilter.py`): a label that the
    returns show to be wrong stops being heard. select: the taught DQN (direct) and that critic
    both learn, and each episode is played by the one whose recent episodes succeed more often,
    evaluation too (`planner/heads.py`). prior: no bonus and no margin loss; a second network
    learns the teacher's choices and adds --prior-weight times its confidence to the Q-values,
    which learn around it by TD on the environment's reward alone, so the teacher sets where the
    Q-values start but cannot change which policy is optimal (`planner/prior.py`). prior-select:
    the prior as with prior, and each episode played either by the prior's own choice (the
    teacher as learnt) or by the sum, whichever's recent episodes succeed more often, evaluation
    too (as with select). tiebreak: the prior learns the teacher's choices as with prior, the
    Q-values learn by TD on the environment's reward alone without it (pure DQN's), and the
    planner, in training and evaluation, takes the prior's choice wherever its Q-value is within
    --filter-delta of the best, else the best: the teacher breaks the near ties, the returns veto
    it where they show it wrong (no lock-in on a teacher wrong the same way in every state).
    tiebreak-select (the default): the networks of tiebreak, and each episode played either by
    the tiebreak rule or by the Q-values' own greedy choice, whichever's recent episodes earned
    the higher return (each at least a fifth of the episodes): a teacher whose tie-breaking costs
    return stops being heard, and the Q-values explore the states whose ties a teacher would
    otherwise decide. A third head, the prior's own choice, plays its share of the episodes too,
    and evaluation uses whichever of the three earned most, so a right teacher as learnt can be
    the planner without steering what the Q-values learn from (--select-imitation,
    --imitation-plays; `planner/heads.py`; results and limits in docs/results.md)."""
    prior_weight: float = 0.5
    """--advice prior, prior-select: the Q-value the prior adds to a choice it is sure the teacher makes
    (returns are at most 1)."""
    filter_delta: float = 0.05
    """--advice q-filter: how far below the critic's best choice a label may be rated and still
    pass; tiebreak: how far below the best Q-value the prior's choice may be and still be taken
    (returns are at most 1)."""
    tiebreak_relative: bool = False
    """--advice tiebreak: --filter-delta is a share of the best Q-value, not an amount of it: the
    prior's choice is taken where its Q-value is at least (1 - delta) times the best (where the
    best is not positive, only on an exact tie), so the teacher decides no tie among choices the
    DQN rates all near 0 (`prior.allowed_gap`)."""
    select_imitation: bool = True
    """--advice tiebreak-select (no other mode has it): a third head beside the two rules, the
    prior's own choice (the teacher as the prior has learnt it), judged by the same scores; the
    one that evaluation uses where its episodes earned the most (`planner/heads.py`)."""
    imitation_plays: bool = False
    """--select-imitation: the third head plays only its exploration share of the training
    episodes (about one in eight), so the Q-values learn from the two rules' episodes whatever
    the teacher; --imitation-plays: also those its scores win, so a right teacher plays wherever
    it earns the most (a fast start), and a wrong one that earns enough holds the Q-values at its
    own level (docs/results.md)."""
    probe_envs: int = 0
    """--advice select, prior-select, tiebreak-select: this many of the envs play greedily, no
    epsilon, the heads taking their episodes in turn, and evaluation uses the head whose such
    episodes scored best (`planner/heads.py`); 0: the head whose training episodes did. Early on
    most training decisions are random, so those scores hardly tell the heads apart."""
    tiebreak_budget: float = 0.0
    """--advice tiebreak: the most Q-value the prior's choices may give up over one episode,
    summed over its decisions (each still within --filter-delta of the best); once spent the
    episode goes on by the DQN's own greedy choices (`planner/budget.py`). 0 (the default; 0.05
    lifted no teacher, docs/results.md): no bound beyond --filter-delta at each decision."""
    audit_fraction: float = 0.0
    """Share of the queried states whose bot-oracle choice is also computed, for the logs only:
    with --advice q-filter, the pass rates of the labels that are and are not the oracle's
    (filter/right_pass_rate, filter/wrong_pass_rate). Each audit is one bot plan on the host."""
    skills_dir: pathlib.Path = DEFAULT_SKILLS_DIR
    """Folder with the four frozen skills (train/skills.py run folders)."""
    skill_temperature: float | None = None
    """Temperature of the skills' sampled actions; default: the skill set's own (its skills.json,
    else 1)."""
    log_interval: int = 20_000
    """Frames between log lines; each comes with a greedy held-out evaluation and a checkpoint."""
    eval_episodes: int = 32
    """Held-out evaluation episodes per log interval."""
    resume: bool = False
    """Continue from the latest checkpoint in run_dir (its saved config wins, except frames)."""
    progress: bool = True
    """Show a progress bar on stderr."""
    dqn: dqn.DQNConfig = dqn.DQNConfig()
    net: PlannerNetConfig = PlannerNetConfig()
    llm: LLMConfig = LLMConfig()

    def __post_init__(self):
        # With no teacher the default advice has nothing to hear: pure DQN, whose Q-values alone
        # act (the tiebreak's untrained prior would otherwise break their near ties). Plain
        # tiebreak, the default before tiebreak-select, likewise, so old commands mean the same.
        if self.teacher == "none" and self.advice in TIEBREAK_ADVICE:
            object.__setattr__(self, "advice", "direct")
        if self.advice != "tiebreak-select":  # the third head is tiebreak-select's: nothing to add it to
            object.__setattr__(self, "select_imitation", False)


@dataclasses.dataclass(frozen=True)
class FixedPlannerConfig:
    planner: Literal["bot", "llm", "human"]
    """bot: the BabyAI-bot oracle; llm: the LLM asked at every decision; human: you, in the terminal."""
    env: str = "BabyAI-GoToImpUnlock-v0"
    """Level (any BabyAI level, any grid size)."""
    eval_episodes: int = 32
    """Held-out evaluation episodes."""
    skills_dir: pathlib.Path = DEFAULT_SKILLS_DIR
    """Folder with the four frozen skills (skill run folders)."""
    skill_temperature: float | None = None
    """Temperature of the skills' sampled actions; default: the skill set's own (its skills.json,
    else 1)."""
    max_option_frames: int = 64
    """Frames after which an option that has not reached its subgoal is ended."""
    query_interval: int = 160
    """llm: the longest an option may run before the LLM is asked again (the paper's interval)."""
    gamma: float = 0.99
    """Discount per frame, for the reported return."""
    run_dir: pathlib.Path = pathlib.Path("runs/planner-fixed")
    """llm, human: folder of the label cache (llm_labels.sqlite) and the human planner's pictures."""
    llm: LLMConfig = LLMConfig()
