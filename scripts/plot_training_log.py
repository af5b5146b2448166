#!/usr/bin/env python3
"""A learning curve from featurebooster_train's log: training loss and validation MMA@3 per step.

    featurebooster_train ... 2> run.log
    scripts/plot_training_log.py run.log --title "SIFT+Boost-F stage 4" --output_path curve.svg

Reads the trainer's lines "train: step N / T  loss L ..." and "train: ... validation MMA@3 V;
real pairs MMA@3 R, correct C of M matches per pair" (the real part only with --multiview), the
raw descriptors' line as dashed baselines. Several logs are one run resumed (--resume): later
lines replace earlier ones of the same step. Writes an SVG (stdlib only) atomically. Exits 2 with one line
on stderr when a log has no step lines or cannot be read.
"""

import argparse
import math
import os
import re
import sys
import tempfile

STEP = re.compile(r"^train: step (\d+) / \d+\s+loss (\S+)")
RESUMED = re.compile(r"^train: resumed at step (\d+)")
VALIDATION = re.compile(
    r"^train: (?:step (\d+) validation MMA@3|validation MMA@3 (at the start|of the raw "
    r"descriptors)) ([0-9.eE+-]+)(?:; real pairs MMA@3 ([0-9.eE+-]+), correct ([0-9.eE+-]+))?")

PANEL_W, PANEL_H, MARGIN_L, MARGIN_T, MARGIN_B, GAP = 420, 260, 60, 40, 70, 70
COLOURS = ("#1f77b4", "#d62728", "#2ca02c")


class LogError(Exception):
    pass


def read_logs(paths):
    """{'loss': {step: value}, 'sequences': {...}, 'real': {...}, 'raw': {series: value}}."""
    run = {"loss": {}, "sequences": {}, "real": {}, "raw": {}}
    for path in paths:
        try:
            with open(path, encoding="utf-8", errors="replace") as f:
                lines = f.read().splitlines()
        except OSError as e:
            raise LogError("%s: %s" % (path, e.strerror)) from e
        before = len(run["loss"]) + len(run["sequences"])
        start = 0  # a resumed run validates "at the start" of the step it resumed at
        for line in lines:
            m = RESUMED.match(line)
            if m:
                start = int(m.group(1))
                continue
            m = STEP.match(line)
            if m and math.isfinite(float(m.group(2))):
                run["loss"][int(m.group(1))] = float(m.group(2))
                continue
            m = VALIDATION.match(line)
            if not m:
                continue
            values = {"sequences": float(m.group(3))}
            if m.group(4) is not None:
                values["real"] = float(m.group(4))
            if m.group(2) == "of the raw descriptors":
                run["raw"].update(values)
                continue
            step = start if m.group(2) else int(m.group(1))
            for series, value in values.items():
                run[series][step] = value
        if len(run["loss"]) + len(run["sequences"]) == before:
            raise LogError("%s: no 'train: step' lines of featurebooster_train" % path)
    return run


def nice_ticks(low, high, count=5):
    """Round tick values covering [low, high]."""
    if high <= low:
        high = low + (abs(low) or 1.0) * 0.1
    raw = (high - low) / count
    magnitude = 10 ** math.floor(math.log10(raw))
    step = min((s * magnitude for s in (1, 2, 2.5, 5, 10) if s * magnitude >= raw))
    first = math.floor(low / step) * step
    ticks = []
    t = first
    while t <= high + step * 1e-9:
        ticks.append(round(t, 10))
        t += step
    if ticks[-1] < high:
        ticks.append(round(t, 10))
    return ticks


def label(value):
    return ("%.3f" % value).rstrip("0").rstrip(".") if value != int(value) else str(int(value))


def axes(x0, title, x_range, y_range, x_label, y_label):
    """SVG elements of a panel's frame, grid, ticks and labels over round ticks covering the
    ranges, and px(x, y) -> SVG coordinates."""
    y_ticks = nice_ticks(*y_range)
    x_ticks = nice_ticks(*x_range)
    y_lo, y_hi, x_lo, x_hi = y_ticks[0], y_ticks[-1], x_ticks[0], x_ticks[-1]

    def px(x, y):
        return (x0 + PANEL_W * (x - x_lo) / (x_hi - x_lo),
                MARGIN_T + PANEL_H * (1 - (y - y_lo) / (y_hi - y_lo)))

    out = ['<text x="%.1f" y="%d" font-size="15" text-anchor="middle">%s</text>'
           % (x0 + PANEL_W / 2, MARGIN_T - 14, title)]
    for t in y_ticks:
        _, y = px(x_lo, t)
        out.append('<line x1="%.1f" y1="%.1f" x2="%.1f" y2="%.1f" stroke="#ddd"/>'
                   % (x0, y, x0 + PANEL_W, y))
        out.append('<text x="%.1f" y="%.1f" font-size="11" text-anchor="end">%s</text>'
                   % (x0 - 6, y + 4, label(t)))
    for t in x_ticks:
        x, _ = px(t, y_lo)
        out.append('<text x="%.1f" y="%d" font-size="11" text-anchor="middle">%s</text>'
                   % (x, MARGIN_T + PANEL_H + 16, label(t)))
    out.append('<rect x="%d" y="%d" width="%d" height="%d" fill="none" stroke="#444"/>'
               % (x0, MARGIN_T, PANEL_W, PANEL_H))
    out.append('<text x="%.1f" y="%d" font-size="12" text-anchor="middle">%s</text>'
               % (x0 + PANEL_W / 2, MARGIN_T + PANEL_H + 34, x_label))
    out.append('<text x="%d" y="%.1f" font-size="12" text-anchor="middle" '
               'transform="rotate(-90 %d %.1f)">%s</text>'
               % (x0 - 44, MARGIN_T + PANEL_H / 2, x0 - 44, MARGIN_T + PANEL_H / 2, y_label))
    return out, px


def panel(x0, title, series, baselines, y_label, max_step, x_label="step", min_x=0):
    """SVG elements of one panel: series [(name, colour, {x: value})], dashed baselines; x from
    min_x to max_step (run_benchmark.py plots ratios with it)."""
    values = [v for _, _, points in series for v in points.values()] + list(baselines.values())
    out, px = axes(x0, title, (min_x, max_step), (min(values), max(values)), x_label, y_label)
    legend_y = MARGIN_T + PANEL_H + 52
    for k, (name, colour, points) in enumerate(series):
        steps = sorted(points)
        xy = " ".join("%.1f,%.1f" % px(s, points[s]) for s in steps)
        out.append('<polyline points="%s" fill="none" stroke="%s" stroke-width="2"/>' % (xy, colour))
        if len(steps) <= 40:
            out.extend('<circle cx="%.1f" cy="%.1f" r="3" fill="%s"/>' % (*px(s, points[s]), colour)
                       for s in steps)
        if name in baselines:
            _, y = px(min_x, baselines[name])
            out.append('<line x1="%d" y1="%.1f" x2="%d" y2="%.1f" stroke="%s" '
                       'stroke-dasharray="6,4"/>' % (x0, y, x0 + PANEL_W, y, colour))
        lx, ly = x0 + (k % 2) * 210, legend_y + (k // 2) * 16  # two names a row
        out.append('<line x1="%d" y1="%d" x2="%d" y2="%d" stroke="%s" stroke-width="2"/>'
                   % (lx, ly, lx + 24, ly, colour))
        out.append('<text x="%d" y="%d" font-size="12">%s</text>' % (lx + 30, ly + 4, name))
    if baselines:
        out.append('<text x="%d" y="%d" font-size="11" fill="#555">dashed: the raw descriptors'
                   '</text>' % (x0, legend_y + 20))
    return out


def render(run, title):
    max_step = max(list(run["loss"]) + list(run["sequences"]) + list(run["real"]) + [1])
    names = {"sequences": "homography sequences", "real": "real pairs"}
    validation = [(names[s], COLOURS[k], run[s]) for k, s in enumerate(("sequences", "real"))
                  if run[s]]
    baselines = {names[s]: v for s, v in run["raw"].items() if run[s]}
    width = MARGIN_L + 2 * PANEL_W + GAP + 30
    height = MARGIN_T + PANEL_H + MARGIN_B + 20
    out = []
    if run["loss"]:
        out += panel(MARGIN_L, "training loss", [("loss", "#555", run["loss"])], {}, "loss",
                     max_step)
    if validation:
        out += panel(MARGIN_L + PANEL_W + GAP, "validation MMA@3", validation, baselines,
                     "MMA@3", max_step)
    return svg_document(width, height + 24, title, out)


def svg_document(width, height, title, elements):
    """The SVG text of panels' elements under a title (escaped here), on white."""
    head = ['<svg xmlns="http://www.w3.org/2000/svg" width="%d" height="%d" '
            'font-family="sans-serif">' % (width, height),
            '<rect width="100%" height="100%" fill="white"/>',
            '<text x="%d" y="18" font-size="16" font-weight="bold">%s</text>'
            % (MARGIN_L, escape(title)), '<g transform="translate(0,24)">']
    return "\n".join(head + elements + ["</g></svg>"]) + "\n"


def write_atomically(path, text):
    folder = os.path.dirname(os.path.abspath(path))
    fd, temporary = tempfile.mkstemp(dir=folder, prefix=".plot-", suffix=".svg")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        umask = os.umask(0)  # mkstemp's file is private; the plot gets the usual mode
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise


def escape(text):
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("logs", nargs="+", metavar="LOG", help="featurebooster_train's stderr")
    parser.add_argument("--output_path", required=True, help="the SVG to write")
    parser.add_argument("--title", default="featurebooster_train")
    args = parser.parse_args(argv)
    try:
        run = read_logs(args.logs)
        write_atomically(args.output_path, render(run, escape(args.title)))
    except (LogError, OSError) as e:
        print("plot_training_log: %s" % e, file=sys.stderr)
        return 2
    print("wrote %s (%d logged steps, %d validations)"
          % (args.output_path, len(run["loss"]), len(run["sequences"])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
