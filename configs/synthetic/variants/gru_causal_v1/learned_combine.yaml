# gru_causal_v1.yaml with the learned combination Ỹ − Ỹ_c + MLP([Ỹ, Ỹ_c]) instead of plain subtraction.
model:
  init_args:
    model:
      init_args:
        combine: learned
