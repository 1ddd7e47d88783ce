"""Sizes of the Robo-Saber player model and of its training, in one frozen value with named presets.

``cpu`` fits a 15-minute training run on 2 CPU cores (GENERATOR.md's sizing: about 36 k tokens/s for a
train step at d = 128, so one 27-D token per keyframe and two layers per network); ``paper`` follows the
released Robo-Saber sizes (4 layers, a d = 1024 game encoder, 128 × 8 codes, one token per device) and is
meant for a GPU. ``micro`` is for tests. Architecture keys are stored in every checkpoint and read back
from it, so a checkpoint always rebuilds the network it was trained as.

Where ``paper`` differs from the released Robo-Saber training code (namheegordonkim/robo-saber, commit "Dev
commit" 44273e39: ``train/train_3pgen.py``, ``beaty_common/torch_nets2.py``) — ``PAPER_PRESET_DIFFERENCES``,
for ``--help``; the same in the paper's sizes it shares: batch 512, AdamW, grad clip 1.0 per network, EMA
half-life 500 k samples, 4 VAE and 4 game-encoder layers, game encoder d 1024 / FF 1024 / 4 heads, VAE d 128,
1 style layer, 128 × 8 codes, 16-keyframe chunks of 3 device tokens, 2 history keyframes, 20 notes / bombs /
walls in (−0.1, 2.0] s, Gumbel τ 1, features clipped to ±5, 32 candidates at rollout:

======================  ====================  ==========================  ==========================================
what                    released code         paper preset                why
======================  ====================  ==========================  ==========================================
learning rate           5e-5                  2e-4 peak, 2 000 warm-up    pre-norm layers take a larger rate; fewer
                                              steps, cosine to 5 %        steps than the released ~10⁶
VAE feed-forward width  1024                  128 (ff_mult 1 × d 128)     one ff_mult for both stacks: the game
                                                                          encoder's FF 1024 = 1 × d 1024 matches
token MLP hidden width  1024 (9→1024→128)     128 (9→128→128)             MotionTokens' hidden width is d
layer norm              post-norm             pre-norm                    stable at the larger learning rate
exemplars per item      5                     0…5 drawn per item          the model must serve N_ref 0, 1 and 5
JSD weight λ = 1e-4     on every network      on the VAE encoder only;    under λ the encoders' gradients were
                                              unit on game/style encoder  below AdamW's ε (docs/ARCHITECTURE.md)
style contrast loss     none                  style_weight 0.5, τ 0.1     without it exemplars changed nothing
decoder conditioning    codes + history       + the item's style tokens   with the contrast: exemplars changed nothing
time-to-arrival code    sinusoids ≤ 1 rad/s   raw Δt + sin/cos of 0.1–4   one frame must be resolvable
                                              s periods
======================  ====================  ==========================  ==========================================
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from generator.errors import ModelError

FEATURE_DIM = 27  # per keyframe: head xyz + 6-D, left (rel. head) xyz + 6-D, right xyz + 6-D
N_DEVICES = 3


@dataclass(frozen=True)
class ModelConfig:
    preset: str = "cpu"
    # motion
    stride: int = 4  # 60 Hz frames between keyframes (15 Hz keyframes)
    history: int = 2  # keyframes of committed motion the networks see
    chunk: int = 16  # keyframes a network call generates (64 frames, 1.07 s)
    device_tokens: bool = False  # True: one 9-D token per device and keyframe (paper); False: one 27-D token
    # game state: objects whose time-to-arrival lies in (lookahead_lo, lookahead_hi] s of the chunk's first keyframe
    max_notes: int = 20
    max_bombs: int = 20
    max_walls: int = 20
    lookahead_lo: float = -0.1
    lookahead_hi: float = 2.0
    max_ref: int = 5  # style exemplars per item (0…max_ref drawn per training item)
    # networks
    d_model: int = 128  # motion VAE and style encoder width
    d_game: int = 128  # game encoder width
    n_heads: int = 4
    ff_mult: int = 2  # feed-forward width = ff_mult × width
    vae_layers: int = 2  # encoder and decoder each
    game_layers: int = 2
    style_layers: int = 1
    codes: int = 64  # C categorical channels
    code_dim: int = 8  # D categories per channel
    # loss
    jsd_weight: float = 1e-4  # λ of the JSD between encoder and game-encoder distributions (released code)
    tau: float = 1.0  # Gumbel-softmax temperature (released code: fixed 1)
    style_weight: float = 0.5  # weight of the style contrast (same-player exemplars together; 0 = off)
    style_temperature: float = 0.1  # its softmax temperature over cosine similarities
    # weight of the style tokens' skill target: a linear head on each exemplar's token regresses its player's skill
    # (the mean within-map percentile of the player's train plays' scores, centred); 0 = off, and no head
    skill_weight: float = 0.0
    clip_norm: float = 5.0  # normalised features are clipped to ±clip_norm (released code)

    @property
    def window_frames(self) -> int:
        return self.chunk * self.stride

    def validate(self) -> ModelConfig:
        for f in (
            "stride",
            "history",
            "chunk",
            "max_notes",
            "max_bombs",
            "max_walls",
            "d_model",
            "d_game",
            "n_heads",
            "ff_mult",
            "vae_layers",
            "game_layers",
            "style_layers",
            "codes",
            "code_dim",
        ):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ModelError(f"expected a positive integer, got {v!r}", field=f)
        if not self.skill_weight >= 0:
            raise ModelError(f"expected skill_weight >= 0, got {self.skill_weight}", field="skill_weight")
        if self.max_ref < 0:
            raise ModelError(f"expected max_ref >= 0, got {self.max_ref}", field="max_ref")
        for f in ("d_model", "d_game"):
            if getattr(self, f) % self.n_heads:
                raise ModelError(f"{f} = {getattr(self, f)} is not a multiple of n_heads = {self.n_heads}", field=f)
        if not self.lookahead_lo < 0 < self.lookahead_hi:
            raise ModelError("expected lookahead_lo < 0 < lookahead_hi", field="lookahead")
        return self

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> ModelConfig:
        known = {f.name for f in fields(ModelConfig)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ModelError(f"unknown model parameter(s) {', '.join(unknown)}", field="config")
        return ModelConfig(**d).validate()


@dataclass(frozen=True)
class TrainConfig:
    batch: int = 128
    lr: float = 1e-3  # peak rate: a few thousand CPU steps, not the released 5e-5 × 10⁶ GPU steps
    warmup_steps: int = 200
    min_lr_ratio: float = 0.05  # cosine decay ends at lr × this
    weight_decay: float = 1e-4
    grad_clip: float = 1.0  # per network (VAE, game encoder, style encoder), as the released code
    ema_half_life: float = 20000.0  # samples; the EMA weights are the ones evaluated and used for rollouts
    checkpoint_seconds: float = 60.0
    val_items: int = 600  # held-out chunks for validation
    val_candidates: int = 32

    def to_dict(self) -> dict:
        return asdict(self)


MODEL_PRESETS = {
    "micro": ModelConfig(
        preset="micro", d_model=32, d_game=32, n_heads=2, vae_layers=1, game_layers=1, codes=16, code_dim=4
    ),
    "cpu": ModelConfig(preset="cpu"),
    "paper": ModelConfig(
        preset="paper",
        device_tokens=True,
        d_model=128,
        d_game=1024,
        n_heads=4,
        ff_mult=1,
        vae_layers=4,
        game_layers=4,
        style_layers=1,
        codes=128,
        code_dim=8,
    ),
}
TRAIN_PRESETS = {
    "micro": TrainConfig(
        batch=16, warmup_steps=5, checkpoint_seconds=1e9, val_items=24, val_candidates=4, ema_half_life=200.0
    ),
    "cpu": TrainConfig(),
    "paper": TrainConfig(batch=512, lr=2e-4, warmup_steps=2000, ema_half_life=500_000.0),
}


PAPER_PRESET_DIFFERENCES = (
    "paper preset vs the released Robo-Saber code: learning rate 2e-4 peak with 2000 warm-up steps and cosine "
    "decay (released 5e-5; pre-norm layers take a larger rate); VAE feed-forward 128 (released 1024: one ff_mult "
    "for both stacks); token MLP hidden 128 (released 1024); pre-norm layers (released post-norm); 0-5 exemplars "
    "drawn per item (released 5); JSD λ 1e-4 on the VAE encoder only, unit on the game and style encoders; a "
    "style contrast loss (weight 0.5) and style-conditioned decoder (released none); time-to-arrival as raw Δt + "
    "sin/cos of 0.1-4 s periods (released ≤ 1 rad/s). Same as released: batch 512, grad clip 1.0 per network, EMA "
    "half-life 500 k samples, 4 + 4 layers, game encoder d 1024, 128 × 8 codes, 1 style layer, 32 candidates."
)


def preset(name: str, **overrides) -> tuple[ModelConfig, TrainConfig]:
    """The named (model, training) presets; ``overrides`` may set fields of either."""
    if name not in MODEL_PRESETS:
        raise ModelError(f"unknown preset {name!r}; expected one of {', '.join(MODEL_PRESETS)}", field="preset")
    m_keys = {f.name for f in fields(ModelConfig)}
    t_keys = {f.name for f in fields(TrainConfig)}
    unknown = sorted(set(overrides) - m_keys - t_keys)
    if unknown:
        raise ModelError(f"unknown parameter(s) {', '.join(unknown)}", field="config")
    m = replace(MODEL_PRESETS[name], **{k: v for k, v in overrides.items() if k in m_keys}).validate()
    t = replace(TRAIN_PRESETS[name], **{k: v for k, v in overrides.items() if k in t_keys})
    return m, t
