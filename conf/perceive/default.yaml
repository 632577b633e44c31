# Parameters of stages/perceive.py
{}
