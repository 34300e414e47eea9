# no context: PETS-like dynamics with a single head.
defaults:
  - _base
  - _self_

preset: none
