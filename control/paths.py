"""Where the project's assets live (the repository's ``assets/`` folder)."""

from pathlib import Path

ASSETS = Path(__file__).resolve().parents[1] / "assets"
HAND_XML = ASSETS / "hand.xml"
SCENARIOS = ASSETS / "scenarios"
