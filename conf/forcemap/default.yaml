# Parameters of stages/forcemap.py
{}
