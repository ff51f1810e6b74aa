#!/usr/bin/env python3
"""Joins two rendered recordings of the same scene and renderer settings into
one: the first LEAD frames of LEAD_DIR (noise only), then frames FROM..TO of
WALK_DIR, renumbered, with their ground truth. Frames are linked, not copied.

The seeds stay independent (each source recording has its own base seed), so
the joined recording is what a camera watching an empty scene for a while and
then an occluder would give: the detector's empirical null (daemon/pipeline/
calibrate.h) needs that many event-free frames before it applies.

  compose_eval_recording.py OUT LEAD_DIR LEAD WALK_DIR FROM TO
"""
import os
import re
import sys


def frames_of(d):
    text = open(os.path.join(d, "recording.yaml")).read()
    pattern = re.search(r'pattern: "([^"]+)"', text).group(1)
    return text, pattern


def main():
    if len(sys.argv) != 7:
        sys.exit(__doc__)
    out, lead_dir, lead, walk_dir, first, last = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4], int(
        sys.argv[5]), int(sys.argv[6])
    lead_text, lead_pattern = frames_of(lead_dir)
    walk_text, walk_pattern = frames_of(walk_dir)
    fps = float(re.search(r"^fps: (\S+)", lead_text, re.M).group(1))
    os.makedirs(os.path.join(out, "truth"), exist_ok=True)
    sources = [(lead_dir, lead_pattern, k) for k in range(lead)]
    sources += [(walk_dir, walk_pattern, k) for k in range(first, last + 1)]
    for index, (d, pattern, k) in enumerate(sources):
        for src, dst in ((pattern % k, pattern % index), (f"truth/diff_{k:05d}.exr", f"truth/diff_{index:05d}.exr")):
            target = os.path.join(out, dst)
            if os.path.lexists(target):
                os.remove(target)
            os.symlink(os.path.relpath(os.path.join(d, src), os.path.dirname(target)), target)
        truth = open(os.path.join(d, f"truth/frame_{k:05d}.yaml")).read()
        truth = re.sub(r"^frame: \d+", f"frame: {index}", truth, flags=re.M)
        truth = re.sub(r"^time_s: \S+", f"time_s: {index / fps:g}", truth, flags=re.M)
        truth = re.sub(r"^diff: \S+", f"diff: diff_{index:05d}.exr", truth, flags=re.M)
        open(os.path.join(out, f"truth/frame_{index:05d}.yaml"), "w").write(truth)
    # The lead recording's header, with the count and a note of what was joined.
    text = re.sub(r"count: \d+", f"count: {len(sources)}", lead_text)
    scene = re.search(r"^scene: (\S+)", text, re.M)
    if scene:  # relative to the recording: the same depth as the lead's
        text = text.replace(scene.group(0), "scene: " + os.path.relpath(
            os.path.normpath(os.path.join(lead_dir, scene.group(1))), out))
    text = text.replace("generator:", f"# joined by scripts/compose_eval_recording.py: {lead_dir} frames 0-{lead - 1}, "
                        f"then {walk_dir} frames {first}-{last}\ngenerator:", 1)
    open(os.path.join(out, "recording.yaml"), "w").write(text)
    print(f"{out}: {len(sources)} frames ({lead} from {lead_dir}, {last - first + 1} from {walk_dir})")


if __name__ == "__main__":
    main()
