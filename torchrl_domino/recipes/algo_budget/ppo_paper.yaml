# @package _global_
# The paper's model-free budget (App. D.2): 0.5M steps on CartPole and Pendulum, 5M on the MuJoCo envs,
# evaluated every 10,000 steps.
algo:
  total_frames: ${domino_paper_ppo_frames:${env.env_id}}
  eval_every: 10000
