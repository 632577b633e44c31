# Parameters of stages/grip.py
{}
