"""Regenerate the example notebooks (python examples/make_notebooks.py). The notebooks are
executed by the test suite (nbmake) with SB3_MAFCOA_TINY=1, which shrinks every budget."""

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).parent

QUICKSTART = [
    new_markdown_cell(
        "# MAFC-OA quickstart\n\nBuild the formation env, train MAFC-OA with SB3's "
        "PPO, evaluate it on seeded episodes and render one episode inline.\n\n"
        "Set `SB3_MAFCOA_TINY=1` for a seconds-long smoke run (the test suite does)."
    ),
    new_code_cell(
        "import os\n"
        "TINY = os.environ.get('SB3_MAFCOA_TINY') == '1'\n"
        "BUDGET = 1_200 if TINY else 300_000  # agent-steps\n"
        "EPISODES = 2 if TINY else 50"
    ),
    new_code_cell(
        "from envs import make_env\n"
        "env = make_env('formation-3')\n"
        "obs, _ = env.reset(seed=0)\n"
        "{k: getattr(v, 'shape', v) for k, v in obs['agent_0'].items()}"
    ),
    new_code_cell(
        "from stable_baselines3 import PPO\n"
        "from sb3_mafcoa import MAFCOAPolicy, TeamRolloutBuffer, make_vec_env\n"
        "from stable_baselines3.common.vec_env import VecNormalize\n\n"
        "venv = VecNormalize(make_vec_env('formation-3', n_envs=8, seed=0), norm_obs=False)\n"
        "model = PPO(MAFCOAPolicy, venv, n_steps=128 if not TINY else 50, batch_size=510 if not TINY else 48,\n"
        "            n_epochs=4, seed=0, rollout_buffer_class=TeamRolloutBuffer,\n"
        "            policy_kwargs=dict(features_extractor_kwargs=dict(relative_positions='frame')))\n"
        "model.learn(BUDGET, progress_bar=not TINY)"
    ),
    new_code_cell(
        "from sb3_mafcoa.evaluation import evaluate, MARKDOWN_HEADER\n"
        "summary, episodes = evaluate(model, 'formation-3', episodes=EPISODES, seed=1000)\n"
        "print(MARKDOWN_HEADER); print(summary.row())"
    ),
    new_code_cell(
        "from IPython.display import Image, display\n"
        "from envs.formation.rendering import write_gif\n"
        "from sb3_mafcoa.evaluation import run_episode\n"
        "render_env = make_env('formation-3', render_mode='rgb_array', render_size=240)\n"
        "frames = []\n"
        "result = run_episode(render_env, model, seed=1000, frames=frames)\n"
        "display(Image(filename=str(write_gif(frames, 'quickstart.gif'))))\n"
        "result"
    ),
]

CHECKPOINT = [
    new_markdown_cell(
        "# Load a checkpoint and evaluate over obstacle counts\n\n"
        "Loads a shipped pretrained MAFC-OA checkpoint (`sb3_mafcoa/checkpoints/`), "
        "evaluates it and the classical controller for several obstacle counts, "
        "each also through the safety mask (`sb3_mafcoa/safety.py`: a hand-written shield "
        "beside the policy, not the paper's model), and plots success against obstacle count."
    ),
    new_code_cell(
        "import os\n"
        "TINY = os.environ.get('SB3_MAFCOA_TINY') == '1'\n"
        "EPISODES = 2 if TINY else 50\n"
        "COUNTS = [1, 6] if TINY else [1, 3, 6, 12]"
    ),
    new_code_cell(
        "from sb3_mafcoa.pretrained import available, pretrained_path\n"
        "from sb3_mafcoa.model_io import load_model\n"
        "print(available())\n"
        "model = load_model(pretrained_path('mafcoa', 'obstacles-3'))\n"
        "# the same weights with the safety mask in the policy (policy_kwargs['safety_mask'])\n"
        "shielded = load_model(pretrained_path('mafcoa-shielded', 'obstacles-3'))\n"
        "shielded.policy.safety_mask"
    ),
    new_code_cell(
        "from envs.scenarios import scenario_config\n"
        "from sb3_mafcoa.evaluation import evaluate\n"
        "from sb3_mafcoa.safety import make_evaluated_expert\n"
        "policies = {'MAFC-OA': lambda k: model, 'MAFC-OA + mask': lambda k: shielded}\n"
        "for name in ('classical', 'classical-shielded'):\n"
        "    policies[name] = lambda k, name=name: make_evaluated_expert(\n"
        "        name, scenario_config('obstacles-3', n_obstacles=k))\n"
        "rows = {name: [] for name in policies}\n"
        "for k in COUNTS:\n"
        "    for name, policy in policies.items():\n"
        "        summary, _ = evaluate(policy(k), 'obstacles-3', EPISODES, 1000, n_obstacles=k)\n"
        "        rows[name].append(summary.success_rate)\n"
        "rows"
    ),
    new_code_cell(
        "%matplotlib inline\n"
        "import matplotlib.pyplot as plt\n"
        "for name, values in rows.items():\n"
        "    plt.plot(COUNTS, values, marker='o', label=name)\n"
        "plt.xlabel('obstacles'); plt.ylabel(f'success ({EPISODES} seeded episodes)')\n"
        "plt.ylim(-0.05, 1.05); plt.legend(); plt.show()"
    ),
]


def main() -> None:
    for name, cells in (("quickstart.ipynb", QUICKSTART), ("load_checkpoint.ipynb", CHECKPOINT)):
        for i, cell in enumerate(cells):  # fixed ids: regenerating leaves unchanged cells unchanged
            cell["id"] = f"{Path(name).stem}-{i}"
        nb = new_notebook(
            cells=cells,
            metadata={
                "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}
            },
        )
        nbformat.write(nb, HERE / name)
        print(f"wrote {HERE / name}")


if __name__ == "__main__":
    main()
