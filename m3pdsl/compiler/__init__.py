"""Name resolution, checks and lowering of missions."""

from m3pdsl.compiler.frontend import FrontEndResult, compile_text, load_mission, run_front_end

__all__ = ["FrontEndResult", "compile_text", "load_mission", "run_front_end"]
