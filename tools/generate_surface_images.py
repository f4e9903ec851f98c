"""Tabulate the thin plate under a free surface (zspuffin.vehicle.surface_images) for
physics/free_surface.py: writes src/zspuffin/vehicles/surface_images.csv.

    python tools/generate_surface_images.py
"""

import datetime
from pathlib import Path

import numpy as np

from zspuffin.vehicle.surface_images import added_mass_ratio, circulation_ratio

OUT = Path(__file__).resolve().parents[1] / "src" / "zspuffin" / "vehicles" / "surface_images.csv"
# depth/chord nodes: dense near the surface; the rigid lid's loads grow without bound there, so its
# table starts at RIGID_MIN (held below it, physics/free_surface.py)
NODES = np.concatenate([[0.0, 0.002, 0.005], np.geomspace(0.01, 0.1, 17)[:-1], np.geomspace(0.1, 1.0, 25)[:-1],
                        np.geomspace(1.0, 20.0, 14)])
RIGID_MIN = 0.05


def main():
    rows = []
    for x in NODES:
        phi0 = (0.5, 0.5) if x == 0.0 else (circulation_ratio(x, "phi0"), added_mass_ratio(x, "phi0"))
        xr = max(x, RIGID_MIN)
        rigid = (circulation_ratio(xr, "rigid"), added_mass_ratio(xr, "rigid"))
        rows.append((x, *phi0, *rigid))
    rows.append((1e4, 1.0, 1.0, 1.0, 1.0))  # deep (the far field at 1e4 chords: 1 -+ 6e-10)
    head = (f"# thin flat plate under a free surface: circulation and heave added mass over their deep values\n"
            f"# against depth/chord; zspuffin.vehicle.surface_images (discrete vortices, 400 and 800 panels),\n"
            f"# written by tools/generate_surface_images.py on {datetime.date.today().isoformat()}; the rigid lid's\n"
            f"# columns are held at depth/chord {RIGID_MIN} below it\n"
            "depth_chord,circulation_phi0,added_mass_phi0,circulation_rigid,added_mass_rigid\n")
    OUT.write_text(head + "".join(",".join(f"{v:.6f}" for v in r) + "\n" for r in rows))
    print(f"wrote {OUT} ({len(rows)} depths)")


if __name__ == "__main__":
    main()
