# Parameters of stages/select.py
{}
