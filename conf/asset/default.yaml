# Parameters of stages/asset.py
{}
