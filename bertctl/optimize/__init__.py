"""The CPG stage: black-box optimization of the gait parameters and re-evaluation of the best candidates."""
