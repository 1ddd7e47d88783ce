"""Categorical Codebook Matching player model (Starke et al. 2024, as adapted by Robo-Saber).

Four networks:

* a motion VAE *encoder* maps (history, true chunk) to C categorical channels of D logits;
* a *decoder* maps one code per channel (one-hot, C × D), the history and the item's style tokens back to
  the chunk;
* a *style encoder* turns each exemplar (history, chunk, objects) into one token;
* a *game encoder* maps (history, objects ahead, the item's style tokens) to C × D logits.

Training reconstructs the chunk from a straight-through Gumbel sample of the encoder's logits and pulls the
encoder's and game encoder's distributions together with a per-channel Jensen–Shannon divergence (both sides
get gradients, as in the released code: the encoder's weighted by λ, the game side's at unit weight — see
``forward``). Sampling draws codes from the game encoder alone and decodes them.

Motion enters every network as raw keyframe features; the model normalises them with statistics it keeps in
buffers (``feat_mean``, ``feat_std``). Token layout and fixes over the released code: history keyframes and
chunk keyframes take distinct learned positions (0…H-1 and H…H+T-1), every token gets a learned token-type
embedding added before the Transformer, and exemplar style tokens form an unordered set.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from generator.model.batch import BOMB_DIM, NOTE_DIM, WALL_DIM, Batch, GameState
from generator.model.config import FEATURE_DIM, N_DEVICES, ModelConfig

# token types (one learned embedding each, per network)
READOUT, HISTORY, CHUNK, NOTE, BOMB, WALL, STYLE = range(7)
N_TYPES = 7
_EPS = 1e-6  # Gumbel uniforms are kept in [_EPS, 1 - _EPS]
_LN2 = math.log(2.0)
_MIN_STD = 1e-4
TRAIN_GROUPS = 3  # row groups of a training step's padding trim (padding_groups): 2, 3, 4 groups cut the
# padded tokens of a mini-world batch by 17, 23, 25 % (benchmarks/RESULTS.md)


# ----------------------------------------------------------------------------------------------------------
# categorical helpers


def jsd_from_logits(p_logits: Tensor, q_logits: Tensor) -> Tensor:
    """Jensen–Shannon divergence (nats) per channel between softmax(p) and softmax(q) over the last axis.

    (..., C, D) × 2 -> (..., C), computed from log-softmax so extreme logits stay finite; clamped to
    [0, ln 2], the bounds rounding can cross.
    """
    lp = F.log_softmax(p_logits, dim=-1)  # (..., C, D)
    lq = F.log_softmax(q_logits, dim=-1)  # (..., C, D)
    lm = torch.logsumexp(torch.stack([lp, lq]), dim=0) - _LN2  # (..., C, D) log of the mixture
    kl_p = (lp.exp() * (lp - lm)).sum(-1)  # (..., C)
    kl_q = (lq.exp() * (lq - lm)).sum(-1)  # (..., C)
    return (0.5 * (kl_p + kl_q)).clamp(0.0, _LN2)  # (..., C)


def gumbel_noise(like: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """Standard Gumbel noise shaped like ``like``, drawn only from ``generator`` (on the generator's device)."""
    device = generator.device if generator is not None else like.device
    u = torch.rand(like.shape, generator=generator, device=device, dtype=torch.float32)
    u = u.clamp(_EPS, 1.0 - _EPS).to(device=like.device, dtype=like.dtype)
    return -torch.log(-torch.log(u))  # like.shape


def _one_hot_argmax(x: Tensor) -> Tensor:
    return F.one_hot(x.argmax(-1), x.shape[-1]).to(x.dtype)  # x.shape


def straight_through(logits: Tensor, tau: float = 1.0, generator: torch.Generator | None = None) -> Tensor:
    """Straight-through Gumbel-softmax over the last axis.

    The value is exactly the one-hot argmax of (logits + g) / tau; the gradient is that of
    softmax((logits + g) / tau). Written ``hard + (soft - soft.detach())`` so the forward value carries no
    rounding from adding and subtracting ``soft``.
    """
    y = (logits + gumbel_noise(logits, generator)) / tau  # (..., D)
    soft = y.softmax(-1)  # (..., D)
    return _one_hot_argmax(y) + (soft - soft.detach())  # (..., D)


def gumbel_max(logits: Tensor, generator: torch.Generator | None = None, argmax: bool = False) -> Tensor:
    """One-hot sample over the last axis (Gumbel-max, i.e. a draw from softmax(logits)); ``argmax``: the mode."""
    if argmax:
        return _one_hot_argmax(logits)  # (..., D)
    return _one_hot_argmax(logits + gumbel_noise(logits, generator))  # (..., D)


def style_contrast(tokens: Tensor, players: Tensor | None, temperature: float) -> Tensor:
    """Supervised contrastive loss over exemplar tokens (E, d): exemplars of one player are positives.

    For each exemplar with at least one positive: −log Σ_pos exp(s/τ) + log Σ_others exp(s/τ), s the cosine
    similarity; averaged. Without it the style tokens stay nearly constant across players in a short run (their
    spread was 0.1 % of their norm after 400 steps), so neither the decoder nor the game encoder can use them.
    Returns 0 when no exemplar has a positive (or ``players`` is None).
    """
    if players is None or tokens.shape[0] < 2:
        return tokens.new_zeros(())
    z = F.normalize(tokens, dim=-1)  # (E, d)
    sim = z @ z.T / temperature  # (E, E)
    eye = torch.eye(len(z), dtype=torch.bool, device=z.device)
    pos = (players[:, None] == players[None, :]) & ~eye  # (E, E)
    has = pos.any(1)
    if not has.any():
        return tokens.new_zeros(())
    neg_inf = torch.finfo(sim.dtype).min
    all_ = torch.logsumexp(sim.masked_fill(eye, neg_inf), 1)  # (E,)
    good = torch.logsumexp(sim.masked_fill(~pos, neg_inf), 1)  # (E,)
    return (all_ - good)[has].mean()


# ----------------------------------------------------------------------------------------------------------
# building blocks


def _mlp(d_in: int, d_hidden: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_hidden), nn.GELU(), nn.Linear(d_hidden, d_out))


class Segment(NamedTuple):
    """A run of tokens of one type: tokens (N, L, d) and, where some may be absent, mask (N, L) True = present."""

    tokens: Tensor
    kind: int
    mask: Tensor | None = None


class Stack(nn.Module):
    """Typed token segments -> concatenation + type embeddings -> pre-norm Transformer -> final LayerNorm.

    Pre-norm layers train stably at the larger learning rates a short CPU run needs (the released code is
    post-norm). The stack is built with ``enable_nested_tensor=False``: nested tensors with padding masks
    can change results.

    ``keep`` (a slice of token positions) says which outputs the caller reads. A training step (module in
    training mode, gradients on) runs :func:`train_layers`, the same maths as ``nn.TransformerEncoder``'s
    own training path on the same parameters, and evaluates the last layer's queries only at the kept
    positions (keys and values still see every token), in row groups trimmed of common padding
    (:func:`padding_groups`). Elsewhere (sampling, validation) the torch module runs unchanged and the kept
    positions are sliced from its output.
    """

    def __init__(self, d: int, layers: int, cfg: ModelConfig):
        super().__init__()
        self.types = nn.Embedding(N_TYPES, d)
        layer = nn.TransformerEncoderLayer(
            d, cfg.n_heads, cfg.ff_mult * d, dropout=0.0, activation="gelu", batch_first=True, norm_first=True
        )
        self.blocks = nn.TransformerEncoder(layer, layers, norm=nn.LayerNorm(d), enable_nested_tensor=False)

    def forward(self, segments: list[Segment], keep: slice = slice(None)) -> Tensor:
        x = torch.cat([s.tokens + self.types.weight[s.kind] for s in segments], 1)  # (N, L, d)
        present = [
            s.mask if s.mask is not None else s.tokens.new_ones(s.tokens.shape[:2], dtype=torch.bool) for s in segments
        ]
        pad = ~torch.cat(present, 1)  # (N, L) True = padding
        if not (self.training and torch.is_grad_enabled()):
            return self.blocks(x, src_key_padding_mask=pad)[:, keep]  # (N, kept, d)
        groups = padding_groups(segments, keep, TRAIN_GROUPS if x.shape[0] >= 2 * TRAIN_GROUPS else 1)
        if len(groups) == 1 and groups[0][1] is None:
            return train_layers(self.blocks, x, pad, keep)  # (N, kept, d)
        ys, order = [], []
        for rows, cols in groups:
            xg, pg = x.index_select(0, rows), pad.index_select(0, rows)
            if cols is not None:
                xg, pg = xg.index_select(1, cols), pg.index_select(1, cols)
            ys.append(train_layers(self.blocks, xg, pg, keep))  # (n_g, kept, d)
            order.append(rows)
        return torch.cat(ys).index_select(0, torch.argsort(torch.cat(order)))  # (N, kept, d)


def padding_groups(segments: list[Segment], keep: slice, n_groups: int) -> list[tuple[Tensor, Tensor | None]]:
    """Rows of a batch in ``n_groups`` groups of similar object counts, each with the token columns it needs.

    A masked segment's columns past the last present token of every row of a group are padding for all of
    them: masked keys whose outputs nobody reads. Dropping them leaves every kept output unchanged, so a
    training step sorts the rows by how far their masked segments reach, splits them into groups of equal
    size and runs each group on its own columns. Kept positions must lie before the first masked segment.
    Returns (rows (n_g,), columns (L_g,) or None for all).
    """
    N = segments[0].tokens.shape[0]
    device = segments[0].tokens.device
    starts, reach, at = [], [], 0
    for s in segments:
        n = s.tokens.shape[1]
        if s.mask is not None:
            if keep.stop is None or keep.stop > at:
                return [(torch.arange(N, device=device), None)]
            pos = torch.arange(1, n + 1, device=device)
            reach.append((s.mask * pos).amax(1) if n else torch.zeros(N, dtype=torch.long, device=device))
        starts.append(at)
        at += n
    if not reach:
        return [(torch.arange(N, device=device), None)]
    reach = torch.stack(reach, 1)  # (N, masked segments)
    order = torch.argsort(reach.sum(1), stable=True)
    out = []
    for rows in order.tensor_split(n_groups):
        widths = iter(reach.index_select(0, rows).amax(0).tolist())
        cols = [
            torch.arange(a, a + (next(widths) if s.mask is not None else s.tokens.shape[1]), device=device)
            for a, s in zip(starts, segments)
        ]
        out.append((rows, torch.cat(cols)))
    return out


def _self_attention(attn: nn.MultiheadAttention, xq: Tensor, xkv: Tensor, bias: Tensor) -> Tensor:
    """Multi-head attention of queries ``xq`` (N, Lq, d) over ``xkv`` (N, L, d) with an additive key bias
    (N, 1, 1, L): ``F.multi_head_attention_forward``'s arithmetic (packed input projection, scaled dot-product
    attention, output projection) in the batch-first layout, without its layout copies."""
    N, Lq, d = xq.shape
    h = attn.num_heads
    w, b = attn.in_proj_weight, attn.in_proj_bias
    if xq is xkv:
        q, k, v = F.linear(xkv, w, b).view(N, -1, 3, h, d // h).permute(2, 0, 3, 1, 4)  # 3 × (N, h, L, dh)
    else:
        q = F.linear(xq, w[:d], b[:d]).view(N, Lq, h, d // h).transpose(1, 2)  # (N, h, Lq, dh)
        k, v = F.linear(xkv, w[d:], b[d:]).view(N, -1, 2, h, d // h).permute(2, 0, 3, 1, 4)  # 2 × (N, h, L, dh)
    o = F.scaled_dot_product_attention(q, k, v, attn_mask=bias)  # (N, h, Lq, dh)
    return attn.out_proj(o.transpose(1, 2).reshape(N, Lq, d))  # (N, Lq, d)


def train_layers(blocks: nn.TransformerEncoder, x: Tensor, pad: Tensor, keep: slice) -> Tensor:
    """Pre-norm encoder layers + final norm on (N, L, d) tokens with padding ``pad`` (N, L), returning only the
    ``keep`` positions' outputs (N, kept, d). Tokens outside ``keep`` only feed keys and values of the last
    layer, so its queries, feed-forward and the final norm run at the kept positions alone; the outputs there
    equal the full stack's. Dropout is 0 in every layer (``Stack`` builds them so)."""
    bias = torch.zeros(pad.shape, dtype=x.dtype, device=x.device).masked_fill(pad, float("-inf"))[:, None, None]
    layers = blocks.layers
    for i, layer in enumerate(layers):
        y = layer.norm1(x)  # (N, L, d)
        if i == len(layers) - 1 and keep != slice(None):
            x = x[:, keep] + _self_attention(layer.self_attn, y[:, keep], y, bias)  # (N, kept, d)
        else:
            x = x + _self_attention(layer.self_attn, y, y, bias)  # (N, L, d)
        x = x + layer.linear2(layer.activation(layer.linear1(layer.norm2(x))))
    return blocks.norm(x)


class MotionTokens(nn.Module):
    """Normalised keyframes (N, L, 27) -> tokens (N, L·k, d) with learned keyframe positions.

    k = 1 (one 27-D token per keyframe) or, with ``cfg.device_tokens``, k = 3 tokens of 9 features (head, left,
    right) plus a learned device embedding. Keyframe ``i`` of a run starting at position ``start`` gets
    position ``start + i``; history runs start at 0 and chunk runs at H.
    """

    def __init__(self, cfg: ModelConfig, d: int):
        super().__init__()
        self.per = N_DEVICES if cfg.device_tokens else 1
        self.width = FEATURE_DIM // self.per
        self.mlp = _mlp(self.width, d, d)
        self.pos = nn.Embedding(cfg.history + cfg.chunk, d)
        self.device_emb = nn.Embedding(self.per, d) if self.per > 1 else None

    def slots(self, start: int, n: int) -> Tensor:
        """Position (+ device) embeddings of keyframes start … start+n-1: (n·k, d)."""
        idx = torch.arange(start, start + n, device=self.pos.weight.device).repeat_interleave(self.per)  # (n·k,)
        emb = self.pos(idx)  # (n·k, d)
        if self.device_emb is not None:
            emb = emb + self.device_emb.weight.repeat(n, 1)  # (n·k, d)
        return emb

    def forward(self, x: Tensor, start: int) -> Tensor:
        N, L, _ = x.shape
        tok = self.mlp(x.reshape(N, L * self.per, self.width))  # (N, L·k, d)
        return tok + self.slots(start, L)  # (N, L·k, d)


class ObjectTokens(nn.Module):
    """Notes, bombs and walls -> one segment each, embedded by their own MLPs; absent slots are zeroed first
    so that whatever the padding holds (even NaN) cannot reach present tokens."""

    def __init__(self, d: int):
        super().__init__()
        self.note = _mlp(NOTE_DIM, d, d)
        self.bomb = _mlp(BOMB_DIM, d, d)
        self.wall = _mlp(WALL_DIM, d, d)

    @staticmethod
    def _embed(net: nn.Module, x: Tensor, mask: Tensor, kind: int) -> Segment:
        x = torch.where(mask[..., None], x, torch.zeros((), dtype=x.dtype, device=x.device))  # (N, n, DIM)
        return Segment(net(x), kind, mask)  # (N, n, d)

    def forward(self, game: GameState) -> list[Segment]:
        return [
            self._embed(self.note, game.notes, game.notes_mask, NOTE),
            self._embed(self.bomb, game.bombs, game.bombs_mask, BOMB),
            self._embed(self.wall, game.walls, game.walls_mask, WALL),
        ]


def scatter_style(tokens: Tensor, ex_item: Tensor, n_ref: Tensor, B: int, slots: int) -> tuple[Tensor, Tensor]:
    """Flat exemplar tokens (E, d) -> per-item slots (B, slots, d) and their mask (B, slots), True = present.

    Exemplars of an item are contiguous (``ex_item`` non-decreasing); an exemplar's slot is its rank within
    its item. A slot is present if it was filled and its rank is below ``n_ref``; exemplars beyond ``slots``
    are dropped.
    """
    E, d = tokens.shape
    items = torch.arange(B, device=ex_item.device)  # (B,)
    first = torch.searchsorted(ex_item.contiguous(), items)  # (B,) first exemplar
    rank = torch.arange(E, device=ex_item.device) - first[ex_item]  # (E,)
    keep = rank < slots  # (E,)
    idx = (ex_item[keep], rank[keep])
    out = tokens.new_zeros(B, slots, d).index_put(idx, tokens[keep])  # (B, slots, d)
    filled = torch.zeros(B, slots, dtype=torch.bool, device=tokens.device)
    filled = filled.index_put(idx, torch.ones((), dtype=torch.bool, device=tokens.device))  # (B, slots)
    within = torch.arange(slots, device=tokens.device)[None] < n_ref.to(tokens.device)[:, None]  # (B, slots)
    return out, filled & within


def masked_mean(slots: Tensor, present: Tensor) -> Tensor:
    """Mean of the present slots (B, R, d) → (B, d); zeros for an item with none."""
    w = present.to(slots.dtype)[..., None]  # (B, R, 1)
    return (slots * w).sum(1) / w.sum(1).clamp_min(1.0)  # (B, d)


# ----------------------------------------------------------------------------------------------------------
# the four networks (inputs already normalised)


class MotionEncoder(nn.Module):
    """[history (H), chunk (T)] -> Transformer -> the chunk's outputs flattened -> MLP -> logits (B, C, D)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d, cd = cfg.d_model, cfg.codes * cfg.code_dim
        self.tokens = MotionTokens(cfg, d)
        self.stack = Stack(d, cfg.vae_layers, cfg)
        self.head = _mlp(cfg.chunk * self.tokens.per * d, cd, cd)

    def forward(self, history: Tensor, chunk: Tensor) -> Tensor:
        B, H, _ = history.shape
        hist = self.tokens(history, 0)  # (B, H·k, d)
        tgt = self.tokens(chunk, H)  # (B, T·k, d)
        y = self.stack([Segment(hist, HISTORY), Segment(tgt, CHUNK)], keep=slice(hist.shape[1], None))  # (B, T·k, d)
        y = y.flatten(1)  # (B, T·k·d)
        return self.head(y).view(B, self.cfg.codes, self.cfg.code_dim)  # (B, C, D)


class MotionDecoder(nn.Module):
    """Codes (B, C, D) + history (+ the item's style slots) -> normalised chunk (B, T, 27), predicted as a
    change from the last history keyframe (the chunk starts where the player is, which a short CPU run learns
    fast). The mean style token is added to every chunk token, and the style slots are tokens too: they let
    the player's signature (swing amplitudes, posture) come from the exemplars
    rather than from the codes: a small codebook trained for minutes cannot resolve it, and reconstruction
    then trains the style encoder directly."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d, cd = cfg.d_model, cfg.codes * cfg.code_dim
        self.tokens = MotionTokens(cfg, d)
        self.n_out = cfg.chunk * self.tokens.per
        self.expand = _mlp(cd, cd, self.n_out * d)
        self.style_in = nn.Linear(cfg.d_game, d)
        self.stack = Stack(d, cfg.vae_layers, cfg)
        self.out = nn.Linear(d, self.tokens.width)

    def forward(self, codes: Tensor, history: Tensor, style: tuple[Tensor, Tensor] | None = None) -> Tensor:
        B, H, _ = history.shape
        T = self.cfg.chunk
        hist = self.tokens(history, 0)  # (B, H·k, d)
        chunk = self.expand(codes.flatten(1)).view(B, self.n_out, -1)  # (B, T·k, d)
        chunk = chunk + self.tokens.slots(H, T)  # (B, T·k, d)
        segs = [Segment(hist, HISTORY), Segment(chunk, CHUNK)]
        if style is not None:
            slots = self.style_in(style[0])  # (B, R, d)
            chunk = chunk + masked_mean(slots, style[1])[:, None]  # (B, T·k, d)
            segs = [Segment(hist, HISTORY), Segment(chunk, CHUNK), Segment(slots, STYLE, style[1])]
        y = self.stack(segs, keep=slice(hist.shape[1], hist.shape[1] + self.n_out))  # (B, T·k, d)
        delta = self.out(y).reshape(B, T, FEATURE_DIM)  # (B, T, 27)
        return history[:, -1:] + delta  # (B, T, 27)


class StyleEncoder(nn.Module):
    """Each exemplar [read-out, history (H), chunk (T), notes, bombs, walls] -> one token (E, d_game)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.tokens = MotionTokens(cfg, d)
        self.objects = ObjectTokens(d)
        self.stack = Stack(d, cfg.style_layers, cfg)
        self.out = nn.Linear(d, cfg.d_game)

    def forward(self, ex_history: Tensor, ex_chunk: Tensor, ex_game: GameState) -> Tensor:
        E, H, _ = ex_history.shape
        if E == 0:
            return ex_history.new_zeros(0, self.cfg.d_game)  # (0, d_game)
        readout = ex_history.new_zeros(E, 1, self.cfg.d_model)  # (E, 1, d)
        segs = [
            Segment(readout, READOUT),
            Segment(self.tokens(ex_history, 0), HISTORY),
            Segment(self.tokens(ex_chunk, H), CHUNK),
            *self.objects(ex_game),
        ]
        y = self.stack(segs, keep=slice(0, 1))[:, 0]  # (E, d)
        return self.out(y)  # (E, d_game)


class GameEncoder(nn.Module):
    """[read-out, history (H), notes, bombs, walls, style slots (max_ref)] -> read-out -> MLP -> (B, C, D).

    The read-out token starts as the mean of the item's present style tokens."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d_game
        self.tokens = MotionTokens(cfg, d)
        self.objects = ObjectTokens(d)
        self.stack = Stack(d, cfg.game_layers, cfg)
        self.head = _mlp(d, d, cfg.codes * cfg.code_dim)

    def forward(self, history: Tensor, game: GameState, style: tuple[Tensor, Tensor]) -> Tensor:
        B = history.shape[0]
        slots, present = style  # (B, R, d), (B, R)
        # the read-out starts as the mean of the item's style tokens (zero without exemplars): a direct path
        # from the exemplars to the logits, besides attention to the style slots
        readout = masked_mean(slots, present)[:, None]  # (B, 1, d)
        segs = [
            Segment(readout, READOUT),
            Segment(self.tokens(history, 0), HISTORY),
            *self.objects(game),
            Segment(slots, STYLE, present),
        ]
        y = self.stack(segs, keep=slice(0, 1))[:, 0]  # (B, d)
        return self.head(y).view(B, self.cfg.codes, self.cfg.code_dim)  # (B, C, D)


# ----------------------------------------------------------------------------------------------------------
# the model


class PlayerModel(nn.Module):
    """The four networks, the feature normalisation and the training loss; see the module docstring."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg.validate()
        self.register_buffer("feat_mean", torch.zeros(FEATURE_DIM))
        self.register_buffer("feat_std", torch.ones(FEATURE_DIM))
        self.encoder = MotionEncoder(cfg)
        self.decoder = MotionDecoder(cfg)
        self.style_encoder = StyleEncoder(cfg)
        self.game_encoder = GameEncoder(cfg)
        self._init_weights()
        # the style tokens' skill target (cfg.skill_weight; training only), made after the networks' draws so they
        # are the same with it or without; absent when off, so checkpoints of models without it keep their keys
        self.skill_head = nn.Linear(cfg.d_game, 1) if cfg.skill_weight > 0 else None
        if self.skill_head is not None:
            nn.init.normal_(self.skill_head.weight, std=0.02)
            nn.init.zeros_(self.skill_head.bias)

    def _init_weights(self) -> None:
        """Normal(0, 0.02) for every weight matrix and embedding, zero biases, unit LayerNorms; the decoder's
        output layer starts near zero so an untrained model predicts "stay where you are"."""
        for m in self.modules():
            if isinstance(m, (nn.Linear, nn.Embedding)):
                nn.init.normal_(m.weight, std=0.02)
            if isinstance(m, nn.Linear) and m.bias is not None:
                nn.init.zeros_(m.bias)
            if isinstance(m, nn.MultiheadAttention):
                nn.init.normal_(m.in_proj_weight, std=0.02)
                nn.init.zeros_(m.in_proj_bias)
            if isinstance(m, nn.LayerNorm):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        nn.init.normal_(self.decoder.out.weight, std=1e-3)

    # normalisation ---------------------------------------------------------------------------------------
    @torch.no_grad()
    def set_normalisation(self, mean, std) -> None:
        """Copy feature statistics (27,) into the buffers; std is floored at 1e-4."""
        self.feat_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.feat_std.copy_(torch.as_tensor(std, dtype=torch.float32).clamp_min(_MIN_STD))

    def normalise(self, x: Tensor) -> Tensor:
        clip = self.cfg.clip_norm
        return ((x - self.feat_mean) / self.feat_std).clamp(-clip, clip)  # (..., 27)

    def denormalise(self, x: Tensor) -> Tensor:
        return x * self.feat_std + self.feat_mean  # (..., 27)

    # the networks on raw features -------------------------------------------------------------------------
    def encode(self, history: Tensor, target: Tensor) -> Tensor:
        """Raw history (B, H, 27) and true chunk (B, T, 27) -> encoder logits (B, C, D)."""
        return self.encoder(self.normalise(history), self.normalise(target))

    def _decode_norm(self, codes: Tensor, history: Tensor, style=None) -> Tensor:
        return self.decoder(codes, self.normalise(history), style)  # (B, T, 27) normalised

    def decode(self, codes: Tensor, history: Tensor, style: tuple[Tensor, Tensor] | None = None) -> Tensor:
        """Codes (B, C, D) (one-hot or soft), raw history and the items' style slots (``context``; None: no
        exemplars) -> raw chunk features (B, T, 27)."""
        return self.denormalise(self._decode_norm(codes, history, style))

    def style(self, ex_history: Tensor, ex_chunk: Tensor, ex_game: GameState) -> Tensor:
        """Raw exemplars -> one style token each (E, d_game); E may be 0."""
        return self.style_encoder(self.normalise(ex_history), self.normalise(ex_chunk), ex_game)

    def style_slots(self, style_tokens: Tensor, ex_item: Tensor, n_ref: Tensor, B: int) -> tuple[Tensor, Tensor]:
        """Flat style tokens (E, d_game) -> each item's slots (B, max_ref, d_game) and their mask (B, max_ref)."""
        return scatter_style(style_tokens, ex_item, n_ref, B, self.cfg.max_ref)

    def context(self, batch: Batch) -> tuple[Tensor, Tensor]:
        """The style slots of a batch's items, from their exemplars."""
        tokens = self.style(batch.ex_history, batch.ex_chunk, batch.ex_game)  # (E, d_game)
        return self.style_slots(tokens, batch.ex_item, batch.n_ref, batch.size)

    def game_logits(
        self, history: Tensor, game: GameState, style_tokens: Tensor, ex_item: Tensor, n_ref: Tensor
    ) -> Tensor:
        """Raw history, objects ahead and each item's style tokens -> code logits (B, C, D)."""
        style = self.style_slots(style_tokens, ex_item, n_ref, history.shape[0])
        return self.game_encoder(self.normalise(history), game, style)

    # training and sampling ---------------------------------------------------------------------------------
    def forward(self, batch: Batch, generator: torch.Generator | None = None) -> tuple[dict, dict]:
        """Reconstruct ``batch.target`` through a straight-through code sample; match the game encoder to the
        encoder. Returns ({recon, enc_logits, game_logits}, {mse, jsd, loss})."""
        if batch.target is None:
            raise ValueError("forward needs batch.target; use sample() for batches without targets")
        enc = self.encode(batch.history, batch.target)  # (B, C, D)
        codes = straight_through(enc, self.cfg.tau, generator)  # (B, C, D)
        tokens = self.style(batch.ex_history, batch.ex_chunk, batch.ex_game)  # (E, d_game)
        style = self.style_slots(tokens, batch.ex_item, batch.n_ref, batch.size)  # (B, R, d_game), (B, R)
        pred = self._decode_norm(codes, batch.history, style)  # (B, T, 27) normalised
        game = self.game_encoder(self.normalise(batch.history), batch.game, style)  # (B, C, D)
        mse = F.mse_loss(pred, self.normalise(batch.target))
        jsd = jsd_from_logits(enc, game).mean()
        # λ weighs the JSD's pull on the VAE encoder against reconstruction (the released balance). The game
        # and style encoders have no other objective, so they take the JSD at unit weight: scaled by λ = 1e-4
        # their gradients (the style encoder's, two networks deep, ~1e-9) sink under AdamW's ε and they barely
        # train. Gradients to the encoder are unchanged; values are the same as the released loss's.
        objective = (
            mse
            + self.cfg.jsd_weight * jsd_from_logits(enc, game.detach()).mean()
            + jsd_from_logits(enc.detach(), game).mean()
        )
        contrast = style_contrast(tokens, batch.ex_player, self.cfg.style_temperature)
        objective = objective + self.cfg.style_weight * contrast
        skill = self.skill_loss(tokens, batch.ex_skill)
        objective = objective + self.cfg.skill_weight * skill
        out = {"recon": self.denormalise(pred), "enc_logits": enc, "game_logits": game}
        return out, {
            "mse": mse,
            "jsd": jsd,
            "loss": mse + self.cfg.jsd_weight * jsd,
            "style": contrast,
            "skill": skill,
            "objective": objective,
        }

    def skill_loss(self, tokens: Tensor, skill: Tensor | None) -> Tensor:
        """Mean squared error of the skill head on the exemplars' style tokens (E, d_game) against their players'
        skill (E,) in [0, 1], centred at 0.5; 0 without a head, a target or exemplars. It makes the tokens carry
        skill linearly, from the exemplars' motion alone (the head reads nothing else)."""
        if self.skill_head is None or skill is None or not len(tokens):
            return tokens.new_zeros(())
        return F.mse_loss(self.skill_head(tokens).squeeze(-1), skill.to(tokens.dtype) - 0.5)

    @torch.no_grad()
    def sample(self, batch: Batch, n: int, generator: torch.Generator | None = None, argmax: bool = False) -> Tensor:
        """n candidate chunks per item from the game encoder's codes: raw features (B, n, T, 27).

        Style tokens and logits are computed once per item; each candidate is an independent Gumbel-max
        draw per channel, and all B·n are decoded in one call. ``argmax``: the mode, repeated n times.
        """
        B, T = batch.size, self.cfg.chunk
        style = self.context(batch)  # (B, R, d_game), (B, R)
        logits = self.game_encoder(self.normalise(batch.history), batch.game, style)  # (B, C, D)
        if argmax:
            chunk = self.decode(gumbel_max(logits, argmax=True), batch.history, style)  # (B, T, 27)
            return chunk[:, None].repeat(1, n, 1, 1)  # (B, n, T, 27)
        codes = gumbel_max(logits[:, None].expand(B, n, *logits.shape[1:]), generator)  # (B, n, C, D)
        history = batch.history.repeat_interleave(n, dim=0)  # (B·n, H, 27)
        style_n = tuple(x.repeat_interleave(n, dim=0) for x in style)  # (B·n, R, d), (B·n, R)
        chunk = self.decode(codes.flatten(0, 1), history, style_n)  # (B·n, T, 27)
        return chunk.view(B, n, T, FEATURE_DIM)  # (B, n, T, 27)

    def networks(self) -> dict[str, list[nn.Parameter]]:
        """Parameters per network for per-network gradient clipping: disjoint, covering all of them."""
        head = list(self.skill_head.parameters()) if self.skill_head is not None else []
        return {
            "vae": [*self.encoder.parameters(), *self.decoder.parameters()],
            "game": list(self.game_encoder.parameters()),
            "style": [*self.style_encoder.parameters(), *head],
        }
