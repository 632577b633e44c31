# Parameters of stages/candidates.py
{}
