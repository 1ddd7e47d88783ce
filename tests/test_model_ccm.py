"""Tests of the CCM player model's networks and losses (generator.model.ccm) on the micro preset."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from generator.model.batch import BOMB_DIM, NOTE_DIM, WALL_DIM, Batch, GameState
from generator.model.ccm import PlayerModel, gumbel_max, gumbel_noise, jsd_from_logits, straight_through
from generator.model.config import FEATURE_DIM, preset

MICRO, _ = preset("micro")


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def make_game(n: int, notes: int, bombs: int, walls: int, g: torch.Generator, full: bool = False) -> GameState:
    """Random objects for n rows; each row keeps a random prefix of its slots present (all with ``full``)."""

    def part(count, dim):
        x = torch.randn(n, count, dim, generator=g)
        if full:
            return x, torch.ones(n, count, dtype=torch.bool)
        k = torch.randint(0, count + 1, (n, 1), generator=g)
        return x, torch.arange(count)[None] < k

    return GameState(*part(notes, NOTE_DIM), *part(bombs, BOMB_DIM), *part(walls, WALL_DIM))


def make_batch(cfg, n_ref, notes=4, bombs=2, walls=1, seed=0, full=False) -> Batch:
    """A random batch with n_ref[b] exemplars for item b (any may be 0; all 0 gives E = 0)."""
    g = _gen(seed)
    n_ref = torch.as_tensor(n_ref, dtype=torch.int64)
    B, E, H, T = len(n_ref), int(n_ref.sum()), cfg.history, cfg.chunk
    return Batch(
        history=torch.randn(B, H, FEATURE_DIM, generator=g),
        game=make_game(B, notes, bombs, walls, g, full),
        ex_history=torch.randn(E, H, FEATURE_DIM, generator=g),
        ex_chunk=torch.randn(E, T, FEATURE_DIM, generator=g),
        ex_game=make_game(E, notes, bombs, walls, g, full),
        ex_item=torch.repeat_interleave(torch.arange(B), n_ref),
        n_ref=n_ref,
        target=torch.randn(B, T, FEATURE_DIM, generator=g),
    )


def build(cfg=MICRO, seed=0) -> PlayerModel:
    torch.manual_seed(seed)
    return PlayerModel(cfg)


@pytest.fixture(scope="module")
def model() -> PlayerModel:
    return build()


def logits_of(m: PlayerModel, b: Batch) -> torch.Tensor:
    with torch.no_grad():
        tokens = m.style(b.ex_history, b.ex_chunk, b.ex_game)
        return m.game_logits(b.history, b.game, tokens, b.ex_item, b.n_ref)


def pad_objects(game: GameState, extra: int, g: torch.Generator, fill=None) -> GameState:
    """Append ``extra`` absent slots of every kind holding garbage (or ``fill``)."""

    def grow(x, mask):
        junk = 1e3 * torch.randn(x.shape[0], extra, x.shape[2], generator=g)
        if fill is not None:
            junk.fill_(fill)
        return torch.cat([x, junk], 1), torch.cat([mask, torch.zeros(x.shape[0], extra, dtype=torch.bool)], 1)

    return GameState(
        *grow(game.notes, game.notes_mask), *grow(game.bombs, game.bombs_mask), *grow(game.walls, game.walls_mask)
    )


# -------------------------------------------------------------------------------------------------- helpers


def _np_jsd(p_logits: np.ndarray, q_logits: np.ndarray) -> np.ndarray:
    def softmax(x):
        e = np.exp(x - x.max(-1, keepdims=True))
        return e / e.sum(-1, keepdims=True)

    p, q = softmax(p_logits), softmax(q_logits)
    m = 0.5 * (p + q)
    return 0.5 * (p * np.log(p / m)).sum(-1) + 0.5 * (q * np.log(q / m)).sum(-1)


def test_jsd_matches_numpy():
    g = _gen(1)
    p, q = (
        3 * torch.randn(5, 7, 8, generator=g, dtype=torch.float64),
        3 * torch.randn(5, 7, 8, generator=g, dtype=torch.float64),
    )
    got = jsd_from_logits(p, q)
    assert got.shape == (5, 7)
    np.testing.assert_allclose(got.numpy(), _np_jsd(p.numpy(), q.numpy()), rtol=1e-9, atol=1e-12)
    got32 = jsd_from_logits(p.float(), q.float())
    np.testing.assert_allclose(got32.numpy(), _np_jsd(p.numpy(), q.numpy()), rtol=1e-4, atol=1e-6)


def test_jsd_symmetric_zero_and_bounded():
    g = _gen(2)
    p, q = torch.randn(64, 16, 4, generator=g), torch.randn(64, 16, 4, generator=g)
    torch.testing.assert_close(jsd_from_logits(p, q), jsd_from_logits(q, p))
    assert jsd_from_logits(p, p).abs().max() < 1e-6
    extreme_p = 50 * torch.sign(torch.randn(64, 16, 4, generator=g))
    extreme_q = -extreme_p
    for a, b in ((extreme_p, extreme_q), (100 * p, -100 * p), (p, q)):
        d = jsd_from_logits(a, b)
        assert torch.isfinite(d).all() and (d >= 0).all() and (d <= math.log(2)).all()
    # disjoint one-hot distributions sit at the upper bound
    onehot = torch.tensor([[50.0, -50.0]])
    assert jsd_from_logits(onehot, -onehot).item() == pytest.approx(math.log(2), abs=1e-6)


def test_straight_through_value_and_gradient():
    g = _gen(3)
    logits = torch.randn(6, 10, 5, generator=g, dtype=torch.float64, requires_grad=True)
    weight = torch.randn(6, 10, 5, generator=g, dtype=torch.float64)
    tau = 0.7
    hard = straight_through(logits, tau, _gen(11))
    assert set(hard.detach().unique().tolist()) <= {0.0, 1.0}
    hard32 = straight_through(logits.detach().float().requires_grad_(True), tau, _gen(12))
    assert set(hard32.detach().unique().tolist()) <= {0.0, 1.0} and (hard32.detach().sum(-1) == 1).all()
    assert (hard.detach().sum(-1) == 1).all()
    (hard * weight).sum().backward()
    grad_st = logits.grad.clone()

    noise = gumbel_noise(logits, _gen(11))  # same seed -> the same noise
    y = (logits.detach() + noise) / tau
    assert torch.equal(hard.detach().argmax(-1), y.argmax(-1))
    leaf = logits.detach().clone().requires_grad_(True)
    ((torch.softmax((leaf + noise) / tau, -1)) * weight).sum().backward()
    torch.testing.assert_close(grad_st, leaf.grad)


def test_gumbel_max_samples_softmax():
    logits = torch.tensor([1.0, 0.0, -1.0, 2.0])
    draws = gumbel_max(logits.expand(20000, 4), _gen(4))
    assert (draws.sum(-1) == 1).all()
    torch.testing.assert_close(draws.mean(0), logits.softmax(-1), atol=0.015, rtol=0)
    assert torch.equal(gumbel_max(logits, argmax=True), torch.tensor([0.0, 0.0, 0.0, 1.0]))


# --------------------------------------------------------------------------------------------------- shapes


def _check_all(m: PlayerModel, b: Batch):
    cfg = m.cfg
    B, C, D, T = b.size, cfg.codes, cfg.code_dim, cfg.chunk
    enc = m.encode(b.history, b.target)
    assert enc.shape == (B, C, D)
    assert m.decode(straight_through(enc, generator=_gen(0)), b.history).shape == (B, T, FEATURE_DIM)
    assert m.decode(straight_through(enc, generator=_gen(0)), b.history, m.context(b)).shape == (B, T, FEATURE_DIM)
    tokens = m.style(b.ex_history, b.ex_chunk, b.ex_game)
    assert tokens.shape == (b.ex_history.shape[0], cfg.d_game)
    assert m.game_logits(b.history, b.game, tokens, b.ex_item, b.n_ref).shape == (B, C, D)
    out, losses = m(b, _gen(0))
    assert out["recon"].shape == (B, T, FEATURE_DIM)
    assert out["enc_logits"].shape == out["game_logits"].shape == (B, C, D)
    assert set(losses) == {"mse", "jsd", "loss", "style", "skill", "objective"}
    losses["loss"].backward()
    sample = m.sample(b, 3, _gen(0))
    assert sample.shape == (B, 3, T, FEATURE_DIM)
    for t in (*out.values(), *losses.values(), sample, tokens):
        assert torch.isfinite(t).all()
    assert all(torch.isfinite(p.grad).all() for p in m.parameters() if p.grad is not None)


@pytest.mark.parametrize("device_tokens", [False, True])
@pytest.mark.parametrize(
    "objects,n_ref",
    [((0, 0, 0), [1, 0, 2]), ((MICRO.max_notes, MICRO.max_bombs, MICRO.max_walls), [0, 3, 5]), ((3, 1, 2), [0, 0, 0])],
)
def test_shapes_and_finite(objects, n_ref, device_tokens):
    cfg = replace(MICRO, device_tokens=device_tokens)
    _check_all(build(cfg), make_batch(cfg, n_ref, *objects, seed=5))


def test_objects_all_absent_in_some_rows(model):
    b = make_batch(MICRO, [2, 1], notes=3, bombs=2, walls=2)
    none = GameState(
        *(
            torch.zeros_like(t) if t.dtype == torch.bool else t
            for t in (b.game.notes, b.game.notes_mask, b.game.bombs, b.game.bombs_mask, b.game.walls, b.game.walls_mask)
        )
    )
    logits = logits_of(model, replace(b, game=none))
    assert torch.isfinite(logits).all()


# -------------------------------------------------------------------------------------------------- masking


@pytest.mark.parametrize("train", [True, False])  # eval + no_grad takes PyTorch's fused fast path
def test_padded_objects_do_not_change_game_logits(train):
    model = build().train(train)
    b = make_batch(MICRO, [2, 0, 3, 1], notes=4, bombs=2, walls=2, seed=6)
    ref = logits_of(model, b)
    g = _gen(7)
    for fill in (None, float("nan")):
        padded = replace(b, game=pad_objects(b.game, 3, g, fill), ex_game=pad_objects(b.ex_game, 2, g, fill))
        torch.testing.assert_close(logits_of(model, padded), ref, atol=1e-5, rtol=1e-5)


def test_exemplars_of_other_items_do_not_leak(model):
    b = make_batch(MICRO, [2, 3], seed=8)
    ref = logits_of(model, b)
    g = _gen(9)
    # item 1: new exemplar motion and one exemplar fewer
    keep = torch.tensor([0, 1, 2, 3])
    other = replace(
        b,
        ex_history=torch.cat([b.ex_history[:2], torch.randn(2, *b.ex_history.shape[1:], generator=g)]),
        ex_chunk=torch.cat([b.ex_chunk[:2], torch.randn(2, *b.ex_chunk.shape[1:], generator=g)]),
        ex_game=b.ex_game.index(keep),
        ex_item=b.ex_item[keep],
        n_ref=torch.tensor([2, 2]),
    )
    new = logits_of(model, other)
    torch.testing.assert_close(new[0], ref[0], atol=1e-5, rtol=1e-5)
    assert not torch.allclose(new[1], ref[1], atol=1e-4)


def test_exemplars_beyond_n_ref_are_ignored(model):
    b = make_batch(MICRO, [2, 1], seed=10)
    ref = logits_of(model, b)
    # a third exemplar listed for item 0, but n_ref[0] stays 2
    idx = torch.tensor([0, 1, 0, 2])
    extra = replace(
        b,
        ex_history=b.ex_history[idx] + torch.tensor([0, 0, 1, 0.0])[:, None, None],
        ex_chunk=b.ex_chunk[idx],
        ex_game=b.ex_game.index(idx),
        ex_item=torch.tensor([0, 0, 0, 1]),
    )
    torch.testing.assert_close(logits_of(model, extra), ref, atol=1e-5, rtol=1e-5)
    # and n_ref does govern: with n_ref 0 for item 0 its logits change
    assert not torch.allclose(logits_of(model, replace(b, n_ref=torch.tensor([0, 1])))[0], ref[0], atol=1e-4)


def test_batch_equals_single_items(model):
    b = make_batch(MICRO, [1, 0, 3], seed=11)
    whole = logits_of(model, b)
    for i in range(b.size):
        ex = (b.ex_item == i).nonzero().flatten()
        single = Batch(
            b.history[i : i + 1],
            b.game.index(torch.tensor([i])),
            b.ex_history[ex],
            b.ex_chunk[ex],
            b.ex_game.index(ex),
            torch.zeros(len(ex), dtype=torch.int64),
            b.n_ref[i : i + 1],
        )
        torch.testing.assert_close(logits_of(model, single)[0], whole[i], atol=1e-5, rtol=1e-5)


# --------------------------------------------------------------------------------------------- normalising


def test_normalisation_buffers_and_clip():
    m = build()
    assert torch.equal(m.feat_mean, torch.zeros(FEATURE_DIM)) and torch.equal(m.feat_std, torch.ones(FEATURE_DIM))
    mean, std = torch.linspace(-1, 1, FEATURE_DIM), torch.linspace(0, 2, FEATURE_DIM)
    m.set_normalisation(mean, std.numpy())
    assert m.feat_std.min().item() == pytest.approx(1e-4)
    sd = m.state_dict()
    assert torch.equal(sd["feat_mean"], mean)
    x = mean + 0.5 * m.feat_std
    torch.testing.assert_close(m.denormalise(m.normalise(x)), x)
    assert m.normalise(torch.full((FEATURE_DIM,), 1e6)).max().item() == MICRO.clip_norm
    m2 = build(seed=1)
    m2.load_state_dict(sd)
    assert torch.equal(m2.feat_std, m.feat_std)


def test_untrained_decoder_stays_near_last_keyframe(model):
    b = make_batch(MICRO, [1, 1], seed=12)
    codes = gumbel_max(model.encode(b.history, b.target), _gen(0))
    with torch.no_grad():
        chunk = model.decode(codes, b.history)
    assert (chunk - b.history[:, -1:]).abs().max() < 0.1


# ----------------------------------------------------------------------------------------------- training


def _train(m: PlayerModel, b: Batch, steps: int, lr: float, seed: int = 0) -> list[float]:
    opt = torch.optim.Adam(m.parameters(), lr)
    g = _gen(seed)
    mses = []
    for _ in range(steps):
        _, losses = m(b, g)
        opt.zero_grad()
        losses["loss"].backward()
        opt.step()
        mses.append(losses["mse"].item())
    return mses


def test_overfits_a_fixed_batch():
    # lr 3e-3: reaches ~0.1 % of the initial error in 150 steps (lr 1e-3 needs ~300 for < 1 %)
    b = make_batch(MICRO, [1, 0, 2, 1], notes=3, bombs=1, walls=0, seed=13, full=True)
    mses = _train(build(), b, steps=150, lr=3e-3)
    assert mses[-1] < 0.02 * mses[0], (mses[0], mses[-1])


def test_same_seed_same_weights_and_training():
    a, b = build(seed=3), build(seed=3)
    assert all(torch.equal(v, b.state_dict()[k]) for k, v in a.state_dict().items())
    assert not torch.equal(build(seed=4).decoder.out.weight, a.decoder.out.weight)
    batch = make_batch(MICRO, [1, 2], seed=14)
    _train(a, batch, 5, 1e-3, seed=5)
    _train(b, batch, 5, 1e-3, seed=5)
    assert all(torch.equal(v, b.state_dict()[k]) for k, v in a.state_dict().items())


def test_sample_determinism(model):
    b = make_batch(MICRO, [2, 0, 1], seed=15)
    s1, s2 = model.sample(b, 4, _gen(1)), model.sample(b, 4, _gen(1))
    assert s1.shape == (3, 4, MICRO.chunk, FEATURE_DIM)
    assert torch.equal(s1, s2)
    assert not torch.equal(s1, model.sample(b, 4, _gen(2)))
    assert not torch.equal(s1[:, 0], s1[:, 1])  # candidates differ
    top = model.sample(b, 3, _gen(1), argmax=True)
    assert torch.equal(top[:, 0], top[:, 1]) and torch.equal(top[:, 0], top[:, 2])


def test_sample_candidate_decodes_its_own_history(model):
    b = make_batch(MICRO, [1, 1], seed=16)
    s = model.sample(b, 2, _gen(0), argmax=True)
    logits = logits_of(model, b)
    with torch.no_grad():
        direct = model.decode(gumbel_max(logits, argmax=True), b.history, model.context(b))
    torch.testing.assert_close(s[:, 0], direct, atol=1e-5, rtol=1e-5)


def test_networks_partition_parameters(model):
    groups = model.networks()
    assert set(groups) == {"vae", "game", "style"}
    ids = [id(p) for ps in groups.values() for p in ps]
    assert len(ids) == len(set(ids))
    assert set(ids) == {id(p) for p in model.parameters()}


# ------------------------------------------------------------------------------------------------- presets


def test_paper_preset_forward_shapes():
    cfg, _ = preset("paper")
    m = build(cfg)
    b = make_batch(cfg, [1, 2], notes=3, bombs=1, walls=1, seed=17)
    with torch.no_grad():
        out, losses = m(b, _gen(0))
    assert out["recon"].shape == (2, cfg.chunk, FEATURE_DIM)
    assert out["game_logits"].shape == (2, cfg.codes, cfg.code_dim)
    assert torch.isfinite(losses["loss"])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_runs_on_cuda():
    m = build().cuda()
    b = make_batch(MICRO, [2, 0, 1], seed=18).to("cuda")
    _, losses = m(b, torch.Generator("cuda").manual_seed(0))
    losses["loss"].backward()
    assert m.sample(b, 3, torch.Generator().manual_seed(0)).shape == (3, 3, MICRO.chunk, FEATURE_DIM)


def test_objective_weights_the_jsd_by_lambda_for_the_encoder_only():
    """The encoder gets ∇mse + λ∇JSD (the released loss); the game and style encoders get ∇JSD at unit weight."""
    m = build()
    b = make_batch(MICRO, [2, 0, 3, 1], seed=11)

    def grads(loss_of):
        m.zero_grad()
        _, losses = m(b, generator=_gen(5))
        loss_of(losses).backward()
        return {n: (p.grad.clone() if p.grad is not None else torch.zeros_like(p)) for n, p in m.named_parameters()}

    obj = grads(lambda losses: losses["objective"])
    released = grads(lambda losses: losses["loss"])
    jsd = grads(lambda losses: losses["jsd"])
    mse = grads(lambda losses: losses["mse"])
    lam = MICRO.jsd_weight
    for name, g in obj.items():
        if name.startswith(("encoder.", "decoder.")):
            torch.testing.assert_close(g, released[name], rtol=1e-4, atol=1e-10)
        elif name.startswith("game_encoder."):
            torch.testing.assert_close(g, jsd[name], rtol=1e-4, atol=1e-10)
            assert torch.allclose(released[name], lam * jsd[name], rtol=1e-3, atol=1e-12)
        else:  # the style encoder feeds the decoder (mse) and the game encoder (jsd)
            assert name.startswith("style_encoder.")
            torch.testing.assert_close(g, mse[name] + jsd[name], rtol=1e-4, atol=1e-9)


# -------------------------------------------------------------------------------------------------- training path
def _module_path(self, segments, keep=slice(None)):
    """Stack.forward as torch's own TransformerEncoder computes it, every token through every layer."""
    x = torch.cat([s.tokens + self.types.weight[s.kind] for s in segments], 1)
    present = [
        s.mask if s.mask is not None else s.tokens.new_ones(s.tokens.shape[:2], dtype=torch.bool) for s in segments
    ]
    return self.blocks(x, src_key_padding_mask=~torch.cat(present, 1))[:, keep]


@pytest.mark.parametrize("cfg", [MICRO, preset("cpu")[0]], ids=["micro", "cpu"])
def test_training_path_equals_the_torch_module_path(cfg, monkeypatch):
    """The train step's stack (last-layer queries at read positions only, padding groups) gives the losses and
    gradients of nn.TransformerEncoder on every token, to float rounding; padding garbage (NaN) stays out."""
    from generator.model.ccm import Stack

    torch.manual_seed(0)
    m = PlayerModel(cfg).train()
    n_ref = [0, 1, 5, 3, 2, 0, 4, 1, 5, 2, 3]
    b = make_batch(cfg, n_ref, notes=cfg.max_notes, bombs=3, walls=2, seed=21)
    g = _gen(22)
    b = replace(b, game=pad_objects(b.game, 2, g, float("nan")), ex_game=pad_objects(b.ex_game, 2, g, float("nan")))

    def run():
        m.zero_grad(set_to_none=True)
        out, losses = m(b, generator=_gen(23))
        losses["objective"].backward()
        return out, losses, {n: p.grad.clone() for n, p in m.named_parameters() if p.grad is not None}

    out, losses, grads = run()
    monkeypatch.setattr(Stack, "forward", _module_path)
    ref_out, ref_losses, ref_grads = run()
    for k in ref_losses:
        torch.testing.assert_close(losses[k], ref_losses[k], rtol=1e-5, atol=1e-7)
    for k in ref_out:
        torch.testing.assert_close(out[k], ref_out[k], rtol=1e-5, atol=1e-6)
    assert set(grads) == set(ref_grads)
    for n, ref in ref_grads.items():
        assert torch.isfinite(grads[n]).all(), n
        torch.testing.assert_close(grads[n], ref, rtol=1e-4, atol=1e-4 * float(ref.abs().max()) + 1e-12, msg=n)


def test_padding_groups_partition_rows_and_drop_only_common_padding():
    from generator.model.ccm import Segment, padding_groups

    g = _gen(24)
    N = 10
    lead = Segment(torch.zeros(N, 2, 1), 0)
    masks = [
        torch.arange(6)[None] < torch.randint(0, 7, (N, 1), generator=g),
        torch.arange(3)[None] < torch.randint(0, 4, (N, 1), generator=g),
    ]
    segs = [lead, Segment(torch.zeros(N, 6, 1), 3, masks[0]), Segment(torch.zeros(N, 3, 1), 4, masks[1])]
    present = torch.cat([torch.ones(N, 2, dtype=torch.bool), *masks], 1)
    groups = padding_groups(segs, slice(0, 1), 3)
    rows = torch.cat([r for r, _ in groups])
    assert sorted(rows.tolist()) == list(range(N)) and len(groups) == 3
    for r, cols in groups:
        dropped = torch.ones(present.shape[1], dtype=torch.bool)
        dropped[cols] = False
        assert not present[r][:, dropped].any()  # only columns absent in every row of the group
        assert cols[:2].tolist() == [0, 1]  # the read-out and unmasked tokens stay
    assert padding_groups(segs, slice(0, None), 3)[0][1] is None  # kept positions over a masked segment: no trim


def test_skill_head_trains_the_style_encoder_only_when_asked():
    """skill_weight 0: no head, the same weights and loss as before the field; > 0: the head's MSE on the
    exemplars' tokens enters the objective with its weight and reaches the style encoder."""
    off = build()
    assert off.skill_head is None and not any(k.startswith("skill_head") for k in off.state_dict())
    b = make_batch(MICRO, [2, 0, 3])
    b = replace(b, ex_skill=torch.tensor([0.9, 0.9, 0.1, 0.1, 0.1]))
    _, losses_off = off(b, generator=_gen(1))
    assert float(losses_off["skill"]) == 0.0
    on = build(replace(MICRO, skill_weight=2.0))
    assert on.skill_head is not None
    for k, v in off.state_dict().items():  # the head is initialised last: every other weight is as before
        assert torch.equal(v, on.state_dict()[k]), k
    _, losses = on(b, generator=_gen(1))
    tokens = on.style(b.ex_history, b.ex_chunk, b.ex_game)
    want = torch.mean((on.skill_head(tokens).squeeze(-1) - (b.ex_skill - 0.5)) ** 2)
    assert float(losses["skill"]) == pytest.approx(float(want), rel=1e-6)
    assert float(losses["objective"] - losses_off["objective"]) == pytest.approx(2.0 * float(want), rel=1e-4)
    on.zero_grad()
    on.skill_loss(tokens, b.ex_skill).backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in on.style_encoder.parameters())
    assert all(p.grad is None for p in on.decoder.parameters())
    assert {id(p) for p in on.skill_head.parameters()} <= {id(p) for p in on.networks()["style"]}
