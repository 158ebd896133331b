"""What a graded cell shows: capped output, time limits and hidden tests in plain words.

``Explain`` runs right after nbgrader's ``Execute`` (before the scores are read):

* a cell stopped at its time limit shows "This cell took longer than the N s limit ..."
  instead of ``KeyboardInterrupt`` and ``CellTimeoutError``;
* an error raised while a hidden test ran (the kernel-side guard says so, see guard.py)
  shows as a failed hidden test with the first line of its message, never its code;
* each code cell gets ``metadata.pgcourse``: the seconds it ran, its limit, whether it timed
  out, whether a hidden test failed, and the first line of its error (for the class report).


nbgrader's ``LimitOutput`` keeps the first 1000 *lines* of a cell's text; one line of ten
megabytes, a huge ``repr`` or a large image passes through it. ``CapOutput`` caps the
*characters* of every output of a cell together.
"""

from nbgrader.preprocessors import NbGraderPreprocessor
from traitlets import Dict, Float, Integer

from .guard import HIDDEN_MARKER
from .timing import limit_for, seconds_of

NOTE = "\n... [output truncated by the grader: {n:,} more characters]\n"


def _size(output) -> int:
    if output.get("output_type") == "stream":
        return len(output.get("text", ""))
    if output.get("output_type") == "error":
        return len(output.get("evalue", "")) + sum(len(line) for line in output.get("traceback", []))
    return sum(len(v) if isinstance(v, str) else len(str(v)) for v in output.get("data", {}).values())


class CapOutput(NbGraderPreprocessor):
    """Keep at most ``max_chars`` characters of output per cell; say how much was cut."""

    max_chars = Integer(20_000, help="maximum characters of output per cell (-1: no limit)").tag(config=True)

    def preprocess_cell(self, cell, resources, index):
        if cell.cell_type != "code" or self.max_chars < 0:
            return cell, resources
        budget, kept = self.max_chars, []
        for output in cell.outputs:
            size = _size(output)
            if size <= budget:
                kept.append(output)
                budget -= size
            elif output.get("output_type") == "stream":
                output.text = output.text[:budget] + NOTE.format(n=size - budget)
                kept.append(output)
                budget = 0
            elif output.get("output_type") == "error":
                output.evalue = output.evalue[:budget]
                output.traceback = [line[:budget] for line in output.traceback[:3]] + [NOTE.format(n=size - budget)]
                kept.append(output)
                budget = 0
            else:  # rich output (images, html) that does not fit: drop it, with a note
                kept.append({"output_type": "stream", "name": "stdout", "text": NOTE.format(n=size)})
        cell.outputs = [_node(o) for o in kept]
        return cell, resources


def _node(output):
    from nbformat import from_dict

    return from_dict(output)


TIMEOUT_ERRORS = ("CellTimeoutError", "KeyboardInterrupt")


def timeout_message(limit: float, seconds: float | None) -> str:
    took = f" (it was stopped after {seconds:.1f} s)" if seconds is not None else ""
    return (f"This cell took longer than the {limit:g} s limit{took}. Make it faster: fewer steps, "
            "or look for an endless loop.")


def first_line(text: str) -> str:
    lines = [line.strip() for line in str(text).splitlines() if line.strip()]
    return lines[0] if lines else ""


class Explain(NbGraderPreprocessor):
    """Plain-words errors for time limits and hidden tests; per-cell facts in the metadata."""

    limits = Dict(help="time limit in seconds per cell name (timing.cell_key)").tag(config=True)
    default_limit = Float(30.0, help="time limit of cells not in limits").tag(config=True)

    def preprocess_cell(self, cell, resources, index):
        if cell.cell_type != "code":
            return cell, resources
        seconds = seconds_of(cell)
        limit = limit_for(cell, self.limits, self.default_limit)
        outputs, hidden = [], False
        for output in cell.outputs:
            if output.get("output_type") == "stream" and HIDDEN_MARKER in output.get("text", ""):
                hidden = True
                output.text = "".join(l for l in output.text.splitlines(True) if not l.startswith(HIDDEN_MARKER))
                if not output.text:
                    continue
            outputs.append(output)
        timed_out = any(o.get("output_type") == "error" and o.get("ename") == "CellTimeoutError" for o in outputs)
        if timed_out:
            outputs = [o for o in outputs if not (o.get("output_type") == "error" and o.get("ename") in TIMEOUT_ERRORS)]
            message = timeout_message(limit, seconds)
            outputs.append(_node({"output_type": "error", "ename": "TimeoutError", "evalue": message,
                                  "traceback": [message]}))
        error = ""
        for output in outputs:
            if output.get("output_type") == "error":
                line = first_line(output.get("evalue", ""))
                error = output["ename"] + (": " + line if line else "")
                if hidden and not timed_out:
                    # the first line of the message only: later lines may show expected values
                    output.evalue = line
                    output.traceback = [f"A hidden test failed (its code is not shown): {error}"]
                    error = "hidden test: " + error
                break
        if not error:  # nbgrader gives 0 points to a test cell that wrote to stderr
            stderr = "".join(o.get("text", "") for o in outputs
                             if o.get("output_type") == "stream" and o.get("name") == "stderr")
            if stderr.strip():
                error = "wrote to stderr (a test cell that does scores 0): " + first_line(stderr)
        cell.outputs = outputs
        cell.metadata["pgcourse"] = {"seconds": None if seconds is None else round(seconds, 2), "limit": limit,
                                     "timed_out": timed_out, "hidden_failed": hidden and bool(error),
                                     "error": error}
        return cell, resources
