"""The range rules `clcot_kit.core.config.validate` checks on every preset: (section.field, test,
allowed values in words). Kept apart so config.py stays readable; add a rule here when a field
gains a range."""

from __future__ import annotations

from clcot_kit.core.config_training import ACTION_READOUTS, CACHE_DTYPES

# (field path, test, what is allowed), checked by `validate`: a bad value fails early, by name.
# House rules need the agent and the data files: `config.check_house_config`.
RULES = [
    ("agent.radius", lambda v: v > 0, "> 0"),
    ("policy.action_readout", lambda v: v in ACTION_READOUTS, " or ".join(ACTION_READOUTS)),
    ("policy.cache_dtype", lambda v: v in CACHE_DTYPES, " or ".join(CACHE_DTYPES)),
    ("policy.workers", lambda v: v >= 1, ">= 1"),
    ("agent.forward_step", lambda v: v > 0, "> 0"),
    ("agent.turn_angle", lambda v: 0 < v < 180, "in (0, 180) degrees"),
    ("agent.pitch_step", lambda v: 0 < v < 90, "in (0, 90) degrees"),
    ("agent.max_pitch", lambda v: 0 <= v < 90, "in [0, 90) degrees"),
    ("camera.height", lambda v: v >= 8, ">= 8 pixels"),
    ("camera.width", lambda v: v >= 8, ">= 8 pixels"),
    ("camera.hfov", lambda v: 0 < v < 180, "in (0, 180) degrees"),
    ("camera.min_depth", lambda v: v >= 0, ">= 0"),
    ("nav.cell_size", lambda v: 0 < v <= 0.05, "in (0, 0.05] metres (the issue's <= 5 cm)"),
    ("task.max_steps", lambda v: v >= 1, ">= 1"),
    ("task.success_distance", lambda v: v > 0, "> 0"),
    ("task.min_visible_fraction", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("task.min_start_distance", lambda v: v >= 0, ">= 0"),
    ("splits.n_train_scenes", lambda v: v >= 1, ">= 1"),
    ("splits.n_val_scenes", lambda v: v >= 1, ">= 1"),
    ("demos.train_per_scene", lambda v: v >= 0, ">= 0"),
    ("demos.val_per_scene", lambda v: v >= 0, ">= 0"),
    ("demos.bad_start_rate", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("demos.raw_max_steps", lambda v: v >= 1, ">= 1"),
    ("demos.frame_stride", lambda v: v >= 1, ">= 1"),
    ("demos.workers", lambda v: v >= 0, ">= 0 (0 = every core)"),
    ("cleaning.max_steps", lambda v: v >= 1, ">= 1"),
    ("cleaning.class_balance_ratio", lambda v: v >= 1, ">= 1"),
    ("cleaning.scene_type_balance_ratio", lambda v: v >= 1, ">= 1"),
    ("planner.hallucination_rate", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("planner.relevance_threshold", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("planner.plausible_threshold", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("planner.stop_distance", lambda v: v > 0, "> 0"),
    ("planner.blocked_distance", lambda v: v >= 0, ">= 0"),
    ("confidence.detection_weight", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("confidence.compatible_score", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("confidence.empty_view_certainty", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("confidence.alpha", lambda v: v > 0, "> 0"),
    ("confidence.beta", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("annotate.keep_forward_every", lambda v: v >= 1, ">= 1"),
    ("annotate.keep_turn_every", lambda v: v >= 1, ">= 1"),
    ("annotate.salient_area", lambda v: 0 <= v <= 1, "in [0, 1]"),
    ("annotate.image_stride", lambda v: v >= 1, ">= 1"),
]
