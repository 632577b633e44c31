# Polystyrene (DESIGN §6: rho ~1050, brittle).
name: ps
density_kg_m3: 1050.0
strength_pa: 40.0e6
youngs_modulus_pa: 3.2e9
poisson_ratio: 0.34
brittle: true
safety_factor: 1.5
k_m: 1.0
friction_static: 0.35
friction_dynamic: 0.30
restitution: 0.2
