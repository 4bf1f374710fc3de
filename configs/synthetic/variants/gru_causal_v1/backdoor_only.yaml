# gru_causal_v1.yaml without the counterfactual: diffusion backdoor strata averaged, no subtraction.
model:
  init_args:
    model:
      init_args:
        counterfactual: null
