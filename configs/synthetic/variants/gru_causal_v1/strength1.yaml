# gru_causal_v1.yaml with strata sampled from pure noise (strength 1.0: stratification, the literal
# reading of the paper) and 20 DDIM steps (fewer collapse the samples onto the mean token): the
# observed map no longer reaches the GRU, which has no BEV (the wrapper's guard warns).
model:
  init_args:
    model:
      init_args:
        backdoor:
          init_args:
            strength: 1.0
            sample_steps: 20
