"""The KL term to a frozen copy of the policy (``anchor_kl_coef``; SafetyMaskMixin.set_anchor):
its value, its gradient in PPO's loss, its checks, and how training sets it up and resumes it."""

import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.utils import obs_as_tensor

from sb3_mafcoa.config import ConfigError, load_config
from sb3_mafcoa.safety import SafetyMaskMixin, anchor_kl, policy_copy
from sb3_mafcoa.training import train
from tests.helpers import make_policy, synthetic_team
from tests.test_cli import TINY


def test_anchor_kl_is_the_kl_divergence_from_the_anchor():
    torch.manual_seed(0)
    anchor_logits, logits = torch.randn(7, 5), torch.randn(7, 5)
    expected = torch.distributions.kl_divergence(
        torch.distributions.Categorical(logits=anchor_logits),
        torch.distributions.Categorical(logits=logits),
    ).mean()
    torch.testing.assert_close(anchor_kl(anchor_logits, logits), expected)
    assert float(anchor_kl(logits, logits + 3.0)) == pytest.approx(0.0, abs=1e-6)


def _grads(policy, obs, actions, weights):
    """Gradients of a stand-in PPO loss, ``sum(weights * log_prob)``, from ``evaluate_actions``."""
    policy.zero_grad()
    _, log_prob, _ = policy.evaluate_actions(obs, actions)
    (weights * log_prob).sum().backward()
    return {n: p.grad.clone() for n, p in policy.named_parameters() if p.grad is not None}


def test_the_anchor_term_adds_coef_times_the_kl_gradient_and_nothing_at_the_anchor():
    policy = make_policy(n_agents=3, seed=0)
    obs = obs_as_tensor(synthetic_team(n=3, seed=1), "cpu")
    actions = torch.tensor([0, 3, 4])
    weights = torch.tensor([0.5, -1.0, 2.0])  # stands in for PPO's advantages
    plain = _grads(policy, obs, actions, weights)

    anchored = policy_copy(policy)
    anchored.set_anchor(policy_copy(policy), coef=2.0)
    at_anchor = _grads(anchored, obs, actions, weights)
    assert at_anchor.keys() == plain.keys()
    for name, grad in plain.items():  # the KL's gradient is 0 where the two policies agree
        torch.testing.assert_close(at_anchor[name], grad, atol=1e-6, rtol=1e-5, msg=name)
    assert anchored.pop_anchor_kl() == pytest.approx(0.0, abs=1e-6)

    with torch.no_grad():  # move the policy away from its anchor, and from the plain copy too
        anchored.action_net.bias.add_(torch.tensor([1.0, -1.0, 0.5, 0.0, 0.0]))
        policy.action_net.bias.copy_(anchored.action_net.bias)
    moved = _grads(anchored, obs, actions, weights)
    reference = _grads(policy, obs, actions, weights)
    anchor = anchored._anchor[0]
    policy.zero_grad()
    term = 2.0 * anchor_kl(
        anchor.action_net(anchor.actor_latent(obs)).detach(), policy.action_logits(obs)
    )
    term.backward()
    by_hand = {n: p.grad.clone() for n, p in policy.named_parameters() if p.grad is not None}
    for name, grad in moved.items():
        expected = reference[name] + by_hand.get(name, torch.zeros_like(grad))
        torch.testing.assert_close(grad, expected, atol=1e-6, rtol=1e-5, msg=name)
    assert anchored.pop_anchor_kl() == pytest.approx(float(term.detach()) / 2.0, rel=1e-5)
    assert anchored.pop_anchor_kl() is None
    assert all(not p.requires_grad for p in anchor.parameters())
    assert not anchor.training


def test_set_anchor_refuses_a_bad_coef_or_anchor():
    policy = make_policy(n_agents=3, seed=0)
    with pytest.raises(ValueError, match="anchor coef=0: must be > 0"):
        policy.set_anchor(policy_copy(policy), 0)
    with pytest.raises(ValueError, match="separate policy"):
        policy.set_anchor(policy, 1.0)
    nested = policy_copy(policy)
    nested.set_anchor(policy_copy(policy), 1.0)
    with pytest.raises(ValueError, match="separate policy"):
        policy.set_anchor(nested, 1.0)


@pytest.mark.parametrize(
    "override,needle",
    [
        ("anchor_kl_coef=-1", "anchor_kl_coef=-1: must be a number >= 0"),
        ("anchor_kl_coef=fast", "anchor_kl_coef='fast': must be a number >= 0"),
        ("anchor_kl_coef=true", "anchor_kl_coef=True: must be a number >= 0"),
        ("anchor_kl_coef=0.5", "anchor_kl_coef=0.5 needs a policy to stay near"),
    ],
)
def test_anchor_kl_coef_is_validated(override, needle):
    with pytest.raises(ConfigError, match=needle):
        load_config("mafcoa", "obstacles-3", overrides=["imitation=null", override])


@pytest.fixture
def anchors(monkeypatch) -> list[dict[str, torch.Tensor]]:
    """The weights of every anchor that ``set_anchor`` receives from now on, in order."""
    recorded: list[dict[str, torch.Tensor]] = []
    original_set_anchor = SafetyMaskMixin.set_anchor

    def recording_set_anchor(self, anchor, coef):
        recorded.append({k: v.clone() for k, v in anchor.state_dict().items()})
        original_set_anchor(self, anchor, coef)

    monkeypatch.setattr(SafetyMaskMixin, "set_anchor", recording_set_anchor)
    return recorded


def test_training_with_an_anchor_logs_it_saves_no_copy_and_resumes_it_from_init_from(
    tmp_path, anchors
):
    """The anchor is ``init_from``'s policy, at the start and again after ``--resume`` (it is
    not in the checkpoints, which hold the same weights as an unanchored run's)."""
    tiny = [*TINY, "imitation=null"]
    start = train(
        load_config("mafcoa", "obstacles-3", overrides=tiny),
        log_root=tmp_path / "a",
        progress_bar=False,
        verbose=False,
    )
    start_zip = start / "obstacles-3.zip"
    anchored = load_config(
        "mafcoa", "obstacles-3", overrides=[*tiny, f"init_from={start_zip}", "anchor_kl_coef=1.0"]
    )
    run = train(anchored, log_root=tmp_path / "b", progress_bar=False, verbose=False)
    rows = (run / "progress.csv").read_text().splitlines()
    column = rows[0].split(",").index("train/anchor_kl")
    values = [float(r.split(",")[column]) for r in rows[1:] if r.split(",")[column]]
    assert values and all(v >= 0 for v in values)
    saved = PPO.load(run / "obstacles-3.zip", device="cpu").policy.state_dict()
    assert saved.keys() == PPO.load(start_zip, device="cpu").policy.state_dict().keys()

    anchored.n_timesteps = 1800
    train(anchored, run_dir=run, resume=True, progress_bar=False, verbose=False)
    expected = PPO.load(start_zip, device="cpu").policy.state_dict()
    assert len(anchors) == 2
    for state in anchors:
        for name, value in expected.items():
            torch.testing.assert_close(state[name], value, msg=name)
    last = PPO.load(run / "checkpoints" / "last.zip", device="cpu").policy.state_dict()
    assert not torch.equal(last["action_net.weight"], expected["action_net.weight"])


def test_after_a_warm_start_the_anchor_is_its_policy_also_on_resume(tmp_path, anchors):
    """With ``imitation``, the anchor is the warm start's end (``imitation.zip``), and
    ``--resume`` builds it from there again, not from PPO's ``last.zip``."""
    config = load_config(
        "mafcoa",
        "formation-3",
        overrides=[
            *TINY,
            "imitation={iterations: 1, steps_per_iteration: 20, epochs: 1}",
            "anchor_kl_coef=0.5",
        ],
    )
    run = train(config, log_root=tmp_path, progress_bar=False, verbose=False)
    config.n_timesteps = 1800
    train(config, run_dir=run, resume=True, progress_bar=False, verbose=False)
    warm = PPO.load(run / "imitation.zip", device="cpu").policy.state_dict()
    assert len(anchors) == 2
    for state in anchors:
        for name, value in warm.items():
            torch.testing.assert_close(state[name], value, msg=name)
    last = PPO.load(run / "checkpoints" / "last.zip", device="cpu").policy.state_dict()
    assert not torch.equal(last["action_net.weight"], warm["action_net.weight"])
