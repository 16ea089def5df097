"""The shared families the benches run (``../shared`` beside the repository): name -> folder."""
from pathlib import Path

SHARED = Path(__file__).resolve().parent.parent.parent / "shared"

FAMILIES = {
    "doors4": SHARED / "parts" / "doors4",
    "blanks4": SHARED / "parts" / "blanks4",
    "step3": SHARED / "parts" / "step3",
    "brackets3": SHARED / "parts" / "brackets3",
    "openamr": SHARED / "real" / "openamr",
    "shells": SHARED / "real" / "shells",
}
