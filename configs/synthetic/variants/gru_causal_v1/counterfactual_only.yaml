# gru_causal_v1.yaml without the backdoor: the zero counterfactual and subtraction only.
model:
  init_args:
    model:
      init_args:
        backdoor: null
        n_strata: 1
