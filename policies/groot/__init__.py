"""GR00T-style VLA (Isaac-GR00T N1.7): frozen Qwen3-VL features from layer k, VL adapter,
alternating cross/self-attention DiT, embodiment-specific encoders, flow matching.

Importing the package registers `dexroam_groot` with LeRobot (for
`lerobot-train --policy.discover_packages_path=dexroam_train.policies --policy.type=dexroam_groot`);
modeling and processor modules load lazily through LeRobot's naming convention.
"""

from dexroam_train.policies.groot.configuration_groot import DexroamGrootConfig

__all__ = ["DexroamGrootConfig"]
