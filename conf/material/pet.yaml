# Polyethylene terephthalate, thin-walled disposable cups (DESIGN §6: rho ~1350, yield 56-62 MPa).
name: pet
density_kg_m3: 1350.0
strength_pa: 59.0e6
youngs_modulus_pa: 2.8e9
poisson_ratio: 0.37
brittle: false
safety_factor: 1.0
k_m: 1.0
friction_static: 0.25      # PET on steel 0.19-0.25; a finger pad grips at least as well
friction_dynamic: 0.20
restitution: 0.2
