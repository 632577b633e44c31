# Interaction mode: the normalised force scaling factor lambda in [0, 1] (paper §III-A).
name: default
lambda: 0.7
