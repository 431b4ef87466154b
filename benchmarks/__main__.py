"""``python -m benchmarks``: run the suite (quick mode by default); see ``benchmarks/README.md``."""

import sys

from benchmarks.harness import STAGES, main

# Stages registered here rather than in harness.STAGES (whose owner edits it): title and timeouts.
STAGES.setdefault("occluders_runtime", {"title": "Dynamic occluders in sgShade: frame time", "quick": 90,
                                        "full": 2400})
STAGES.setdefault("dynamic_occluders", {"title": "Dynamic rigid occluders: V_ssdf x V_spheres against ray tracing", "quick": 60, "full": 900})
STAGES.setdefault("cluster", {"title": "Scale-out: vertex SSDF chunks on a real Dask cluster", "quick": 60,
                              "full": 900})
STAGES.setdefault("cluster_faults", {"title": "Faults on a real Dask cluster: a worker killed at a random moment",
                                     "quick": 240, "full": 1500})
STAGES.setdefault("animation", {"title": "Animated example: bake once, frames against per-frame references",
                                "quick": 240, "full": 3000})
STAGES.setdefault("runtime_tiers", {"title": "Runtime quality tiers: cost and error", "quick": 240, "full": 3000})
STAGES.setdefault("instancing", {"title": "Instancing and many small meshes: bake time, bytes, image error",
                                 "quick": 600, "full": 3000})
STAGES.setdefault("hostile_input", {"title": "Hostile input and faults", "quick": 600, "full": 2400})
STAGES.setdefault("interior", {"title": "An interior through one opening: the Cornell box", "quick": 600,
                               "full": 2400})
STAGES.setdefault("mitsuba", {"title": "The reference against Mitsuba 3", "quick": 300, "full": 1800})
STAGES.setdefault("diffuse_split", {"title": "The Cornell box's diffuse error, decomposed", "quick": 900,
                                    "full": 2400})
STAGES.setdefault("lightmap_size", {"title": "Lightmap side by measured interpolation error", "quick": 300,
                                    "full": 900})
STAGES.setdefault("minified_textures", {"title": "Minified textures: preview against reference", "quick": 120,
                                        "full": 600})

sys.exit(main())
