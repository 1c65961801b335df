"""Models, ranks and checkpoints: shapes, masking, learning, ties, round trips."""

import numpy as np
import pytest
import torch

from eqa.house.catalog import SEMANTIC_NAMES
from eqa.metrics import answer_metrics, bootstrap_ci, ranks
from eqa.models.checkpoint import load_checkpoint, save_checkpoint
from eqa.models.cnn import OUTPUT_STRIDE, Encoder, MultitaskCNN, encode_rgb, inference_encoder
from eqa.models.nav import LSTMNav
from eqa.models.vqa import BlindModel, QuestionEncoder, VQAModel
from eqa.train.common import seed_everything
from eqa.train.vqa import VQAConfig


def test_cnn_shapes_match_the_paper():
    assert Encoder.feature_dim(224) == 3200  # 32 x 10 x 10, as in the EQA release
    assert Encoder.feature_dim(128) == 512
    with pytest.raises(ValueError, match="too small"):
        Encoder.feature_dim(60)
    m = MultitaskCNN(len(SEMANTIC_NAMES))
    out = m(torch.rand(2, 3, 128, 128))
    s = 128 // OUTPUT_STRIDE
    assert out["seg"].shape == (2, len(SEMANTIC_NAMES), s, s)
    assert out["depth"].shape == (2, s, s) and out["rgb"].shape == (2, 3, s, s)
    assert m.encoder(torch.rand(2, 3, 128, 128)).shape == (2, 512)


def test_the_inference_encoder_gives_the_encoders_features_in_any_batch():
    """Rollouts and feature caches read the fused copy, a few frames a call; training the other."""
    seed_everything(0)
    enc = Encoder()
    for m in enc.modules():  # BatchNorm statistics other than the identity, to fold
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.2, 0.2)
            m.running_var.uniform_(0.5, 2.0)
    frames = torch.randint(0, 256, (11, 160, 160, 3), dtype=torch.uint8)
    with torch.no_grad():
        want = enc.eval()(frames.permute(0, 3, 1, 2).float() / 255)
    fast = inference_encoder(enc)
    assert not any(isinstance(m, torch.nn.MaxPool2d) for m in fast.modules())
    got = encode_rgb(fast, frames)
    assert got.shape == want.shape == (11, Encoder.feature_dim(160))
    assert torch.allclose(got, want, atol=1e-4, rtol=1e-4)
    for batch in (1, 3, 64):  # the features do not depend on how many go through at once
        assert torch.allclose(encode_rgb(fast, frames, batch=batch), got, atol=1e-6, rtol=0)


def test_padded_outputs_are_the_lstms_outputs_on_every_episodes_own_steps():
    """PPO's update runs episodes of similar length together; the steps it reads are unchanged."""
    seed_everything(0)
    nav = LSTMNav(feature_dim=24, vocab_size=30)
    lengths = torch.tensor([3, 17, 1, 9, 17, 4, 12])
    frames = torch.randn(7, 17, 24)
    prev = torch.randint(0, 5, (7, 17))
    q = nav.encode_question(torch.randint(1, 30, (7, 6)), 7)
    want, _ = nav.outputs(frames, prev, q)
    got = nav.padded_outputs(frames, prev, q, lengths, groups=3)
    assert got.shape == want.shape
    own = torch.arange(17)[None] < lengths[:, None]
    assert torch.allclose(got[own], want[own], atol=1e-6)
    # the gradient of a loss on the own steps is the same
    grads = []
    for out in (want, got):
        nav.zero_grad()
        out[own].square().sum().backward(retain_graph=True)
        grads.append(torch.cat([p.grad.flatten() for p in nav.parameters() if p.grad is not None]))
    assert torch.allclose(grads[0], grads[1], atol=1e-5)


def test_question_encoder_ignores_padding():
    seed_everything(0)
    enc = QuestionEncoder(20, hidden=16)
    a = torch.tensor([[1, 5, 6, 2, 0, 0, 0]])
    b = torch.tensor([[1, 5, 6, 2, 0, 0, 0, 0, 0, 0]])  # more padding, same question
    assert torch.allclose(enc(a), enc(b), atol=1e-6)
    c = torch.tensor([[1, 5, 7, 2, 0, 0, 0]])
    assert not torch.allclose(enc(a), enc(c))


def test_vqa_attention_is_a_distribution_over_five_frames():
    seed_everything(0)
    m = VQAModel(vocab_size=20, n_answers=7, feature_dim=32, hidden=16)
    logits, att = m(torch.randint(1, 20, (4, 9)), torch.rand(4, 5, 32))
    assert logits.shape == (4, 7) and att.shape == (4, 5)
    assert torch.allclose(att.sum(1), torch.ones(4)) and (att >= 0).all()


def test_a_few_steps_lower_the_loss():
    """VQA must learn to read the answer from the frames, the blind model from the question."""
    seed_everything(0)
    n, classes = 64, 4
    answers = torch.randint(0, classes, (n,))
    feats = torch.zeros(n, 5, 8)
    feats[torch.arange(n), 2, answers] = 1.0  # the answer is visible in frame 3
    tokens = torch.tensor([[1, 4, 5, 2]] * n)
    for model in (VQAModel(10, classes, 8, hidden=16), BlindModel(10, classes, hidden=16)):
        opt = torch.optim.Adam(model.parameters(), lr=1e-2)
        losses = []
        for _ in range(60):
            loss = torch.nn.functional.cross_entropy(model(tokens, feats)[0], answers)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
        assert losses[-1] < losses[0]
        if isinstance(model, VQAModel):
            assert losses[-1] < 0.3  # it can see the answer
        else:
            assert losses[-1] > 1.0  # it cannot: same question for every answer


def test_ranks_count_only_strictly_higher_scores():
    scores = np.array(
        [
            [0.1, 0.9, 0.5],  # truth 1: best -> rank 1
            [0.5, 0.5, 0.5],  # all tied -> rank 1
            [0.9, 0.2, 0.9],  # truth 1 below two -> rank 3
            [0.3, 0.7, 0.7],  # truth 2 tied with the best -> rank 1
        ]
    )
    truth = np.array([1, 0, 1, 2])
    r = ranks(scores, truth)
    assert r.tolist() == [1, 1, 3, 1]
    m = answer_metrics(r)
    assert m["mean_rank"] == 1.5 and m["accuracy"] == 0.75
    assert m["mrr"] == pytest.approx((1 + 1 + 1 / 3 + 1) / 4)
    lo, hi = bootstrap_ci(np.array([0.0, 1.0] * 50))
    assert lo < 0.5 < hi


def test_checkpoint_round_trip(tmp_path):
    seed_everything(1)
    m = VQAModel(12, 5, 16, hidden=8)
    cfg = VQAConfig(preset="tiny", epochs=1, batch=4, lr=1e-3, hidden=8)
    save_checkpoint(tmp_path / "m.pt", model=m.state_dict(), config=cfg, dataset="abc")
    ck = load_checkpoint(tmp_path / "m.pt")
    assert VQAConfig(**ck["config"]) == cfg and ck["dataset"] == "abc"
    m2 = VQAModel(12, 5, 16, hidden=8)
    m2.load_state_dict(ck["model"])
    x, f = torch.randint(1, 12, (3, 6)), torch.rand(3, 5, 16)
    assert torch.equal(m(x, f)[0], m2(x, f)[0])
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        load_checkpoint(tmp_path / "bad.pt")
    with pytest.raises(FileNotFoundError, match="eqa train"):
        load_checkpoint(tmp_path / "none.pt")
