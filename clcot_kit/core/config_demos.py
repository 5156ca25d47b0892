"""The demonstration stage's configs (paper §IV-A), one frozen dataclass each: the human-like
searcher, raw collection, and cleaning.

Kept apart from clcot_kit.core.config (which re-exports them and holds them in `Preset`) so that
each file stays readable.
"""

from __future__ import annotations

from dataclasses import dataclass

PRIORS = ("layout", "flat")
"""The searcher's beliefs about rooms (`SearcherConfig.prior`)."""


@dataclass(frozen=True)
class SearcherConfig:
    """Behaviour and imperfection of the human-like searcher (clcot_kit.demos.searcher), seeded
    per episode. The rates were calibrated on validation episodes to the paper's human row; the
    geometric fields are the searcher's habits, chosen on the grid's 5 cm cells."""

    look_around_probability: float = 0.9
    """Chance of an opening panorama (a full turn in place); Habitat-Web saw most people do it."""
    room_look_probability: float = 0.3
    """Chance, on entering a room for the first time, of walking to its middle and looking
    around (checking the room)."""
    semantic_weight: float = 8.0
    """Metres of extra walking a person accepts per unit of P(target | room type): how strongly
    common sense steers the search. 0 gives plain nearest-frontier exploration. 8 m (issue 11,
    was 1 m): in the 7-10-room houses a person walks past a room or two to reach the one that
    usually holds the target; with 1 m the prior was worth nothing (measured: -1 SPL point)."""
    guess_noise: float = 2.0
    """Std (metres) of a fixed per-room error on frontier scores: wrong guesses about rooms.
    2 m (was 5 m, which drowned the prior's at most 1 m): guesses are wrong now and then, not
    mostly."""
    detour_rate: float = 0.4
    """Chance that a new exploration goal is a random frontier (detours, curiosity). 0.4 (was
    0.5) keeps val SPL in the human band (35-50) with the stronger prior above."""
    switch_margin: float = 1.0
    """A new frontier must score this many metres better to abandon the current one (people
    commit to a direction instead of dithering)."""
    hesitation_rate: float = 0.01
    """Chance per exploring step of a hesitation: a glance aside and back, or down and up."""
    slow_rate: float = 0.02
    """Chance per episode of a slow, hesitant searcher (`slow_hesitation_rate` instead of
    `hesitation_rate`): some crowd workers dawdle, which is where the raw set's episodes over the
    step cap come from."""
    slow_hesitation_rate: float = 0.5
    """Chance per exploring step of a hesitation on a slow day: half the steps, so a slow search
    runs long (the raw set's episodes over the step cap)."""
    glance_aside_share: float = 0.5
    """Share of hesitations that glance aside (turn and back) rather than down and up: nothing
    favours one, so each is as likely."""
    notice_probability: float = 0.8
    """Chance per frame that a visible target is noticed."""
    notice_fraction: float = 0.002
    """Smallest share of the frame a target must cover to be noticed at all."""
    notice_distance: float = 1.0
    """Metres within which a visible target is noticed with `notice_probability`; beyond, the
    chance falls with the square of the distance (a far object is a few pixels), so people walk
    closer before they are sure."""
    recheck_notice_probability: float = 1.0
    """Chance per frame of noticing a visible target once nothing is left to explore (during the
    last look-arounds): a person who has searched everywhere looks hard at everything."""
    wander_rate: float = 0.15
    """Chance per exploring step of an aimless step: a turn to a random side and a step forward."""
    wander_max_turns: int = 2
    """Most turns before an aimless step's forward move (0 to this many, equally likely): up to
    60 degrees with 30-degree turns, a drift rather than a new direction."""
    wrong_stop_rate: float = 0.02
    """Chance per episode of taking a look-alike for the target (and stopping beside it)."""
    recall_after: int = 80
    """Steps after glimpsing a target without noticing it at which the searcher goes back to it
    ("wasn't there a towel in that room?")."""
    replan_every: int = 8
    """Steps between re-scoring the frontiers (the map grows as the searcher walks)."""
    give_up_rechecks: int = 2
    """Look-arounds tried once nothing is left to explore, before giving up and stopping."""
    max_goal_actions: int = 8
    """Turns and tilts tried beside the target before stopping anyway."""
    approach_margin: float = 0.05
    """Metres: the approach walks to cells whose centres are this much nearer the target than
    the goal reach (radius + success distance), one 5 cm cell inside, so that the grid's rounding
    does not leave the body just out of reach."""
    stop_margin: float = 0.02
    """Metres: once the body edge is this much inside the success distance the searcher stops
    walking and turns to face the target; a stop at the very edge could fail by a centimetre."""
    min_frontier_cells: int = 8
    """Frontier clusters of fewer cells (5 cm) are ignored: gaps between far rays, not openings
    (a doorway seen face-on gives a frontier as wide as the door)."""
    frontier_tries: int = 2
    """Frontiers tried in one step when the chosen one turns out reached (or no closer): after
    that many the searcher treats the map as explored for this step, so a map of tiny reachable
    frontiers cannot keep it choosing in a loop."""
    visited_half_size: float = 0.6
    """Half the side (metres) of the square of frontier cells struck off where the searcher
    reached a frontier: the spot is explored and so is the floor around it, about two body
    widths either way, so it does not walk back to a neighbouring cell of the same frontier."""
    room_middle_half_size: float = 0.6
    """Half the side (metres) of the square around the middle of a room's seen floor that a room
    check walks to: wide enough that furniture in the middle still leaves free cells in it."""
    pending_gap_weight: float = 2.0
    """While a target is in sight with no seen way to it, a frontier scores its path plus this
    times its distance to the target: a metre nearer the target is worth two metres of walking,
    so the searcher heads for the opening that leads to what it saw."""
    room_check_noise_weight: float = 0.1
    """Per metre of a room's guess error (`guess_noise`), how much less likely a room seems when
    choosing which unentered room to check at the end: the same wrong beliefs that steer the
    frontiers, scaled from metres to P(target | room type)."""

    prior: str = "layout"
    """Where the searcher believes targets are: "layout" reads P(target | room type) from
    data/room_object_prior.csv (a person's common sense); "flat" gives every room type the
    same value (the prior's average), so only distances and the guess errors steer it. The
    flat one exists to measure what the prior is worth (clcot_kit.demos.prior_study)."""

    def __post_init__(self) -> None:
        if self.prior not in PRIORS:
            raise ValueError(
                f"SearcherConfig.prior = {self.prior!r} is not allowed ({' | '.join(PRIORS)})"
            )
        shares = [n for n in _SEARCHER_SHARES if not 0.0 <= getattr(self, n) <= 1.0]
        counts = [n for n in _SEARCHER_COUNTS if getattr(self, n) < 0]
        lengths = [n for n in _SEARCHER_LENGTHS if not getattr(self, n) >= 0.0]  # NaN fails
        for names, allowed in ((shares, "in [0, 1]"), (counts, ">= 0"), (lengths, ">= 0")):
            if names:
                name = names[0]
                raise ValueError(
                    f"SearcherConfig.{name} = {getattr(self, name)!r} is not allowed ({allowed})"
                )
        if self.replan_every < 1 or self.frontier_tries < 1:
            name = "replan_every" if self.replan_every < 1 else "frontier_tries"
            raise ValueError(f"SearcherConfig.{name} = {getattr(self, name)!r} must be >= 1")


_SEARCHER_SHARES = (
    "look_around_probability", "room_look_probability", "detour_rate", "hesitation_rate",
    "slow_rate", "slow_hesitation_rate", "glance_aside_share", "notice_probability",
    "notice_fraction", "recheck_notice_probability", "wander_rate", "wrong_stop_rate",
)  # fmt: skip
_SEARCHER_COUNTS = (
    "wander_max_turns", "recall_after", "give_up_rechecks", "max_goal_actions",
    "min_frontier_cells",
)  # fmt: skip
_SEARCHER_LENGTHS = (
    "guess_noise", "notice_distance", "approach_margin",
    "stop_margin", "visited_half_size", "room_middle_half_size", "pending_gap_weight",
    "room_check_noise_weight",
)  # fmt: skip


@dataclass(frozen=True)
class DemoConfig:
    """Raw demonstration collection (clcot_kit.demos.collect): the analogue of Habitat-Web data."""

    train_per_scene: int = 24
    """Raw human-like demonstrations per training scene. The paper has ~1,250 (70k / 56); small
    keeps a laptop collection to a few minutes."""
    val_per_scene: int = 50
    """Raw demonstrations per validation scene (MP3D-Val has ~200 episodes per scene); enough on
    small that the searcher's calibrated SR is known closely (`demos/raw/demonstrators.md` prints
    its 95% interval)."""
    bad_start_rate: float = 0.05
    """Share of raw episodes whose start is planted off the floor graph, as crowd-sourced episode
    files contain: half overlap furniture (not navigable), half stand inside a footprint (cannot
    reach anything). Habitat-Web's cleaning removed ~23% of its trajectories in all."""
    raw_max_steps: int = 1000
    """Step limit while collecting. People were not cut off at 500, so the raw set keeps longer
    episodes for cleaning to cap, as the paper's did."""
    frame_stride: int = 1
    """Stored frames keep every `frame_stride`-th row and column of the camera image (frames
    re-render exactly from the poses at full size, so storage may be coarser)."""
    workers: int = 0
    """Collection processes; 0 uses every core."""


@dataclass(frozen=True)
class CleaningConfig:
    """Dataset cleaning (clcot_kit.demos.cleaning), paper §IV-A."""

    max_steps: int = 500
    """Trajectories longer than this are removed (the paper caps at 500 steps)."""
    class_balance_ratio: float = 1.5
    """After removing defects, no target class keeps more than this times the median class count
    (extra trajectories are dropped at random, seeded): 'balanced across object classes'."""
    scene_type_balance_ratio: float = 1.5
    """The same cap across scene types (houses binned by size: compact, medium, large)."""


EXPLORER_PRIORS = ("layout", "none")
"""What the frontier explorer knows about rooms (`ExplorerConfig.prior`)."""


@dataclass(frozen=True)
class ExplorerConfig:
    """The frontier explorer (clcot_kit.demos.explorer): a classic frontier-based explorer with
    perfect recognition and no human imperfections, the yardstick of what a layout prior is worth
    to a systematic search."""

    prior: str = "layout"
    """"none": walk to the nearest frontier (Yamauchi's explorer); "layout": score frontiers by
    path length traded against P(target | room type) (`semantic_weight`)."""
    semantic_weight: float = 20.0
    """Metres of extra walking worth one unit of P(target | room type): 20 m is about a house's
    length, so a room that surely holds the target beats any nearer room that surely does not,
    while rooms of similar promise are still taken nearest first."""
    look_around: bool = True
    """Open with a full turn in place, so the first frontiers come from a whole view."""
    notice_fraction: float = 0.002
    """A target covering at least this share of the frame is recognised (perfect recognition
    of what is large enough to make out; the searcher's `notice_fraction`)."""
    min_frontier_cells: int = 8
    """Frontier clusters of fewer 5 cm cells are ignored (the searcher's value: gaps between
    rays, not openings); once none is left, frontiers of any size count."""
    replan_every: int = 8
    """Steps between re-scoring the frontiers: the map grows as it walks."""
    visited_half_size: float = 0.6
    """Half the side (metres) of the square of frontier cells struck off where a frontier was
    reached (the searcher's value)."""
    approach_margin: float = 0.05
    """Metres inside the goal reach that the approach aims for (the searcher's value)."""
    stop_margin: float = 0.02
    """Metres inside the success distance at which it stops walking and faces the target."""
    max_goal_actions: int = 8
    """Turns and tilts tried beside the target before stopping anyway."""
    give_up_rechecks: int = 2
    """Look-arounds tried when no frontier is left, before giving up (the searcher's value)."""

    def __post_init__(self) -> None:
        if self.prior not in EXPLORER_PRIORS:
            raise ValueError(
                f"ExplorerConfig.prior = {self.prior!r} is not allowed "
                f"({' | '.join(EXPLORER_PRIORS)})"
            )
        if self.replan_every < 1:
            raise ValueError(f"ExplorerConfig.replan_every = {self.replan_every!r} must be >= 1")
        lengths = ("semantic_weight", "visited_half_size", "approach_margin", "stop_margin")
        for name in lengths:
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"ExplorerConfig.{name} = {getattr(self, name)!r} must be >= 0")
