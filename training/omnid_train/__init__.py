"""omnid_train: trains the native Diffusion Policy experts that omnid's dp_native plugin serves.

Public API: DiffusionPolicy (encode / predict / predict_epsilon), load_expert, save_expert,
safetensors save_file / load_file, DDPMSchedule. docs/training.md is the format reference.
"""
from .config import ExpertConfig
from .export import load_expert, save_expert
from .policy import DiffusionPolicy
from .safetensors_format import load_file, save_file
from .schedule import DDPMSchedule, ScheduleConfig

__all__ = ["ExpertConfig", "DiffusionPolicy", "load_expert", "save_expert", "load_file", "save_file",
           "DDPMSchedule", "ScheduleConfig"]
