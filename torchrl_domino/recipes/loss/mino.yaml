# MINO: one entangled context with I(c; T) only (the ablation of Sec. 5).
defaults:
  - _base
  - _self_

preset: mino
