"""The paper's model-free figures (Tables 1 and 2 of the NeurIPS 2022 paper): train / test return,
mean ± std over 5 seeds, at its budget (0.5M steps on CartPole and Pendulum, 5M on the MuJoCo envs).

``python -m torchrl_domino.reporting.report`` prints them beside our ``budget=paper`` PPO and PEARL rows. The
paper gives the model-based results only as figures, so there is no such table for them; its text
claims about 1.5× T-MCL's test return on HalfCheetah-m-d and about 2.6× on CrippledAnt-m-d.
"""

from __future__ import annotations

# (env, method) -> (train, test), as printed in the paper (``../shared/paper``, tab:mf-compare and the
# table after it). Plain PPO and the oracle are not in the paper.
MODEL_FREE_TABLE = {
    ("cartpole_swingup_f_l", "pearl"): ("197 ± 12", "175 ± 37"),
    ("cartpole_swingup_f_l", "tmcl"): ("220 ± 27", "182 ± 25"),
    ("cartpole_swingup_f_l", "mino"): ("267 ± 18", "234 ± 46"),
    ("cartpole_swingup_f_l", "domino"): ("299 ± 23", "283 ± 68"),
    ("pendulum_m_l", "pearl"): ("-1265 ± 173", "-1293 ± 134"),
    ("pendulum_m_l", "tmcl"): ("-558 ± 184", "-579 ± 128"),
    ("pendulum_m_l", "mino"): ("-497 ± 162", "-526 ± 219"),
    ("pendulum_m_l", "domino"): ("-405 ± 139", "-436 ± 146"),
    ("ant_m_d", "pearl"): ("153 ± 63", "73 ± 25"),
    ("ant_m_d", "tmcl"): ("176 ± 82", "173 ± 38"),
    ("ant_m_d", "mino"): ("194 ± 95", "184 ± 47"),
    ("ant_m_d", "domino"): ("227 ± 86", "216 ± 52"),
    ("halfcheetah_m_d", "pearl"): ("1802 ± 773", "530 ± 270"),
    ("halfcheetah_m_d", "tmcl"): ("2032 ± 688", "674 ± 395"),
    ("halfcheetah_m_d", "mino"): ("1973 ± 563", "824 ± 498"),
    ("halfcheetah_m_d", "domino"): ("2472 ± 803", "1034 ± 476"),
    ("slim_humanoid_m_d", "pearl"): ("6947 ± 3541", "3697 ± 2674"),
    ("slim_humanoid_m_d", "tmcl"): ("6157 ± 1435", "4136 ± 1528"),
    ("slim_humanoid_m_d", "mino"): ("6179 ± 1123", "4275 ± 1134"),
    ("slim_humanoid_m_d", "domino"): ("7825 ± 1256", "5258 ± 1039"),
    ("hopper_m_d", "pearl"): ("934 ± 242", "874 ± 366"),
    ("hopper_m_d", "tmcl"): ("937 ± 252", "896 ± 238"),
    ("hopper_m_d", "mino"): ("1109 ± 349", "964 ± 323"),
    ("hopper_m_d", "domino"): ("1409 ± 254", "1137 ± 335"),
    ("crippled_ant_m_d", "pearl"): ("182 ± 73", "96 ± 21"),
    ("crippled_ant_m_d", "tmcl"): ("187 ± 65", "109 ± 36"),
    ("crippled_ant_m_d", "mino"): ("206 ± 64", "113 ± 34"),
    ("crippled_ant_m_d", "domino"): ("233 ± 82", "132 ± 27"),
    ("crippled_halfcheetah_m_d", "pearl"): ("2538 ± 783", "1028 ± 445"),
    ("crippled_halfcheetah_m_d", "tmcl"): ("2368 ± 726", "1006 ± 434"),
    ("crippled_halfcheetah_m_d", "mino"): ("2493 ± 664", "1197 ± 424"),
    ("crippled_halfcheetah_m_d", "domino"): ("2503 ± 658", "1326 ± 491"),
}


def model_free_figure(env: str, method: str) -> str:
    """``"train / test"`` of the paper's Table 1 or 2 for ``method`` on ``env``; ``"—"`` where the paper
    has no such row (plain PPO, the oracle). The report also prints ``"—"`` beside a variant's row."""
    figures = MODEL_FREE_TABLE.get((env, method))
    return "—" if figures is None else " / ".join(figures)
