"""An expert's full description: what expert.yaml holds and what rebuilds the module."""
from dataclasses import asdict, dataclass, field
from typing import Dict, List, Optional

from .families import FamilyConfig
from .schedule import ScheduleConfig

MODALITIES = ("state", "rgb", "depth", "pointcloud", "bev")

# Default cameras per modality: an RGB expert looks through the front and wrist cameras; a depth
# expert unprojects the front camera; a point-cloud expert fuses the two static cameras.
DEFAULT_CAMERAS = {"state": [], "rgb": ["front", "wrist"], "depth": ["front"],
                   "pointcloud": ["front", "side"], "bev": ["front", "side", "wrist"]}


@dataclass
class UnetConfig:
    diffusion_step_embed_dim: int = 64
    down_dims: List[int] = field(default_factory=lambda: [32, 64, 128])
    kernel_size: int = 5
    n_groups: int = 8
    cond_predict_scale: bool = True


@dataclass
class TransformerConfig:
    """The adaLN-Zero diffusion transformer (dit.py). 6 layers of width 128 hold 1.90 M parameters
    beside the default U-Net's 1.80 M (an RGB expert's condition; docs/training.md)."""
    n_emb: int = 128
    n_layer: int = 6
    n_head: int = 4
    mlp_ratio: int = 4
    p_drop_attn: float = 0.1  # training only


@dataclass
class RgbConfig:
    image_height: int = 84  # the size the server resizes each camera's image to
    image_width: int = 84
    crop_height: int = 76   # random crop in training, centre crop at inference
    crop_width: int = 76
    backbone_widths: List[int] = field(default_factory=lambda: [16, 32, 64])
    num_kp: int = 32
    feature_dim: int = 64
    # Semantic masks (Imit-Diff's prior, docs/training.md "Mask experts"): labels 1..mask_labels of
    # each camera's <camera>_mask enter the backbone as one-hot channels beside RGB; 0 = no masks.
    mask_labels: int = 0
    mask_dropout: float = 0.0  # training only: per frame and label, that label's mask is blanked
    # Training only: per frame colour jitter (brightness, contrast, saturation, hue), each a
    # maximum relative change (hue: a fraction of a full turn); all 0 = none (policy.color_jitter).
    color_jitter: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    # Training only, with masks: per frame the RGB channels are blanked (black) with this
    # probability, the masks kept, so the policy learns to act from the masks where colours mislead.
    rgb_dropout: float = 0.0
    # Dual resolution (Imit-Diff's fine-detail path, docs/training.md "Dual-resolution experts"):
    # with hires_factor k > 0 each camera is also read at k times image_height x image_width
    # (<camera>_rgb_hi) through a lighter backbone, fused FPN-style with the low-resolution map.
    hires_factor: int = 0
    hires_widths: List[int] = field(default_factory=lambda: [8, 16, 32])


@dataclass
class PointCloudConfig:
    num_points: int = 512
    bounds_min: List[float] = field(default_factory=lambda: [-0.5, -0.5, 0.005])
    bounds_max: List[float] = field(default_factory=lambda: [0.5, 0.5, 0.6])
    pointnet_channels: List[int] = field(default_factory=lambda: [32, 64, 128])
    feature_dim: int = 64


@dataclass
class BevConfig:
    """OmniD's BEV encoder (bev.py), sized for a 2-core CPU (docs/training.md says why)."""
    image_height: int = 84
    image_width: int = 84
    crop_height: int = 76
    crop_width: int = 76
    backbone_widths: List[int] = field(default_factory=lambda: [16, 32])  # stride 4: 76 -> 19
    query_dim: int = 64
    value_dim: int = 32
    nx: int = 16
    ny: int = 16
    bounds_min: List[float] = field(default_factory=lambda: [-0.2, -0.2, 0.0])
    bounds_max: List[float] = field(default_factory=lambda: [0.2, 0.2, 0.24])
    anchors: int = 4
    heads: int = 2
    points: int = 2
    blocks: int = 2
    ffn_dim: int = 128
    self_attention: bool = False
    reduce_channels: List[int] = field(default_factory=lambda: [32, 32])
    feature_dim: int = 128


@dataclass
class LowDimConfig:
    proprio_keys: List[str] = field(default_factory=lambda: ["eef_pos", "gripper"])
    use_proprio: bool = True
    extra_keys: List[str] = field(default_factory=list)  # request `extra` tensors, e.g. "object"
    mlp_sizes: List[int] = field(default_factory=lambda: [64, 64])


@dataclass
class ExpertConfig:
    modality: str = "state"
    cameras: List[str] = field(default_factory=list)
    action_dim: int = 4
    proprio_dim: int = 4
    extra_dims: Dict[str, int] = field(default_factory=dict)
    horizon: int = 16
    n_obs_steps: int = 2
    n_action_steps: int = 8
    dt: float = 0.1
    # The noise-prediction network: Diffusion Policy's U-Net ("unet") or a diffusion transformer.
    backbone: str = "unet"
    unet: UnetConfig = field(default_factory=UnetConfig)
    transformer: TransformerConfig = field(default_factory=TransformerConfig)
    rgb: RgbConfig = field(default_factory=RgbConfig)
    pointcloud: PointCloudConfig = field(default_factory=PointCloudConfig)
    bev: BevConfig = field(default_factory=BevConfig)
    lowdim: LowDimConfig = field(default_factory=LowDimConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    # The model family and its noise parametrization (families.py); ddpm uses `schedule`.
    family: FamilyConfig = field(default_factory=FamilyConfig)
    # {"action": {"min": [...], "max": [...]}, "proprio": {...}, "extra": {key: {...}}}
    normalization: Optional[dict] = None

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> "ExpertConfig":
        d = dict(d)
        sub = {"unet": UnetConfig, "transformer": TransformerConfig, "rgb": RgbConfig, "pointcloud": PointCloudConfig,
               "bev": BevConfig, "lowdim": LowDimConfig, "schedule": ScheduleConfig, "family": FamilyConfig}
        for k, cls in sub.items():
            if k in d and isinstance(d[k], dict):
                d[k] = cls(**d[k])
        # expert.yaml spells the family as `family: edm` + `family_params: {...}`.
        if isinstance(d.get("family"), str):
            d["family"] = FamilyConfig(family=d["family"], **(d.get("family_params") or {}))
        known = ExpertConfig.__dataclass_fields__
        return ExpertConfig(**{k: v for k, v in d.items() if k in known})
