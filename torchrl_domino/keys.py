"""Tensordict keys: the interfaces between the parts of torchrl_domino.

Every component takes its keys through constructor arguments (``in_keys``/``out_keys`` or
``set_keys``); these are the defaults, kept in one place.
"""

OBSERVATION = "observation"
ACTION = "action"
CONFOUNDERS = "confounders"
SETTING_ID = "setting_id"
HISTORY = "history"
HISTORY_MASK = "history_mask"
CONTEXT = "context"
TRAJ_IDS = ("collector", "traj_ids")
