"""Write src/skyform/scenario/builtin/show-10k.yaml from its generator (deterministic)."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from skyform.analysis.suites import show_10k_yaml  # noqa: E402

if __name__ == "__main__":
    path = ROOT / "src" / "skyform" / "scenario" / "builtin" / "show-10k.yaml"
    path.write_text(show_10k_yaml())
    print(f"wrote {path.relative_to(ROOT)}")
