# gru_causal.yaml with strata sampled from pure noise (strength 1.0, the literal reading of the paper):
# the observed map no longer reaches the prediction.
model:
  init_args:
    model:
      init_args:
        backdoor:
          init_args:
            strength: 1.0
