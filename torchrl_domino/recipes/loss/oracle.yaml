# The oracle: the true confounders as one context vector at the input, multiple-choice heads, no InfoNCE.
defaults:
  - _base
  - _self_

preset: oracle
