"""The residual-RL stage: Gymnasium environments, TQC presets, RL runs, training and policy evaluation."""
