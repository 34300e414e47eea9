# @package _global_
# The paper's model-free budget (App. D.2): 0.5M steps on CartPole and Pendulum, 5M on the MuJoCo envs,
# evaluated every 10,000 steps: interim evaluations on 2 train + 4 test settings, every 10th and the last
# 5 on all of them (algo/ppo.yaml). algo.full_eval_every=1 plays every setting at every evaluation.
algo:
  total_frames: ${domino_paper_ppo_frames:${env.env_id}}
  eval_every: 10000
