"""Keys and fixed names shared by the robodesc data loader, models, training and evaluation.

Every batch key is defined here once (the way lerobot's ``utils/constants.py`` defines ``OBS_STATE``);
no other module spells these strings. The batch contract between the loader and the models:

* ``BATCH_REGIONS``: float32 (B, R, F). Frozen-backbone region features of the start image followed by the
  end image (R = 2 * 25 = 50, F = 1280 for EfficientNet-Lite0 at 160 px). Used when the backbone is frozen.
* ``BATCH_IMAGES``: float32 (B, 2, 3, H, W). Start and end frame, RGB in [0, 1] (H = W = 128 by default).
  Used by the from-scratch CNN backbone, trained end to end.
* ``BATCH_JOINTS``: float32 (B, T, D). Joint trace (6 arm joints + gripper, left arm first) resampled to the
  fixed length ``T = config.n_joint_steps``; D = 14, or 28 with the Cartesian part a grounded model reads
  (``robodesc.data.grounding``) appended to each step.
* ``BATCH_TOKENS``: int64 (B, L). ``<sos> w1 ... wn <eos> <pad> ...`` with ``L = config.max_len`` (the
  thesis' 27 *including* ``<sos>`` and ``<eos>``, so at most ``max_len - 2`` words); ``<pad>`` is id 0.
  ``Vocabulary.encode(sentence, config.max_len)`` produces one row.
* ``BATCH_HELD``, ``BATCH_TARGET``: uint8 (B, 3, h, w). Crops of the start frame where the held object
  stood and under its largest turn (``robodesc.data.grounding``); ``BATCH_WHITE`` float32 (B, 3) the
  table's colour in that frame; ``BATCH_GEOMETRY`` float32 (B, G) where and when the events happened.
* ``BATCH_ROLES``: int64 (B, n_roles). Training targets of the role heads: each role's value id, -1 where
  the task lacks the role (``robodesc.models.captioner.grounded.ROLES``).
* ``BATCH_CAPTION``: list[str] (B). The caption the tokens were made from (passthrough).
* ``BATCH_TAGS``: list[str] (B). The episode's tags as a JSON string (passthrough).

A model config declares which of these keys it needs (``CaptionerConfig.input_keys``), so the loader
never has to guess.
"""

BATCH_REGIONS = "image_regions"
BATCH_IMAGES = "images"
BATCH_JOINTS = "joints"
BATCH_TOKENS = "tokens"
BATCH_CAPTION = "caption"
BATCH_TAGS = "tags"
BATCH_HELD = "held_crop"
BATCH_TARGET = "target_crop"
BATCH_WHITE = "table_white"
BATCH_GEOMETRY = "event_geometry"
BATCH_ROLES = "role_targets"

# File names inside a self-describing checkpoint folder (STYLE rule 12). config.json and model.safetensors
# are the names huggingface_hub's PyTorchModelHubMixin writes; the vocabulary is saved beside them.
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
TOKENIZER_FILE = "tokenizer.json"
TRAIN_CONFIG_FILE = "train_config.json"
CHECKSUMS_FILE = "checksums.json"  # sha256 of the weights and the vocabulary (robodesc.checksums)
