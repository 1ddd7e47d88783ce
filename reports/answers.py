"""Every question the report answers: Q1–Q4 (``reports.questions``), Q3's selection rules and shortcut
(``reports.selection_questions``), Q3's style recognition (``reports.style_question``), Q5 and Q6
(``reports.physics_questions``). ``Answers.to_json()`` is what ``build.write_report`` stores as questions.json."""

from __future__ import annotations

from reports import questions as Q
from reports.physics_questions import q5_physics, q6_sweep
from reports.selection_questions import q3_rules
from reports.style_question import q3_style, q3_traces


def answer_all(inp, st=None, n_boot: int = Q.CALIBRATION_BOOT, seed: int = 0) -> Q.Answers:
    ans = Q.answer(inp, st, n_boot=n_boot, seed=seed)
    ans.q3_rules = q3_rules(inp, n_boot=n_boot, seed=seed)
    ans.q3_style = q3_style(inp)
    ans.q3_traces = q3_traces(inp)
    ans.q5 = q5_physics(inp)
    ans.q6 = q6_sweep(inp)
    return ans
