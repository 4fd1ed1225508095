"""The README's benchmark section, written from one ``imurig bench --json`` run (``imurig bench --markdown``, or
``imurig bench --from RUN.json --markdown`` to regenerate it from a saved run without measuring again).

Every ratio says its scope in words next to it: offline or live (causal), synthetic or real data, and which part of
the pipeline it covers. A figure a part did not produce (a peer not installed, no display) is left out with a note.
"""
from __future__ import annotations


def _m(x: float) -> str:
    """Samples/s in M or k."""
    return f"{x / 1e6:.2f} M/s" if x >= 1e5 else f"{x / 1e3:.0f} k/s"


def _g(x, digits: int = 3) -> str:
    return "–" if x is None else f"{x:.{digits}g}"


def _ratio(a, b) -> str:
    return "–" if not a or not b else f"{a / b:.3g}×"


def machine_line(r: dict) -> str:
    m = r["machine"]
    kernels = r.get("kernels") or ("numba" if r.get("numba") else "numpy")
    return (f"Run of {m['date']} on {m['cpu']}, {m['cores']} cores, Python {m['python']}, numpy {m['numpy']}, "
            f"integrator kernels: {kernels}{' (quick: small sizes, not for the README)' if r.get('quick') else ''}.")


def integrate_section(r: dict) -> list[str]:
    speed = r.get("integrate_samples_per_s")
    if not speed:
        return []
    coning = r.get("coning_final_error_deg", {})
    ours = speed.get("imurig")
    out = ["### Gyro integration", "",
           "Offline batch speed on 1e6 samples of smooth random motion (imurig: `centred4`, the default offline "
           "method; scipy and ahrs on 1e5), and the coning oracle's final error after 60 s of 10° coning at 1 Hz "
           "sampled at 100 Hz (noise-free synthetic data: the integration scheme alone).", "",
           "The scipy, ahrs and imufusion figures loop in Python, one call per sample, so their ratios mostly measure "
           "call overhead; vqf's `updateBatch` is a C++ loop.", "",
           "| offline batch | speed | imurig `centred4` faster by | coning error, ° | imurig `centred4` more "
           "accurate by | imurig `causal4` (live) more accurate by |",
           "|---|---|---|---|---|---|"]
    live = coning.get("imurig_live")
    for name, value in speed.items():
        err = coning.get(name)
        label = "imurig (`centred4`, offline)" if name == "imurig" else name
        out.append(f"| {label} | {_m(value)} | {_ratio(ours, value) if name != 'imurig' else '1×'} | {_g(err)} | "
                   f"{_ratio(err, coning.get('imurig')) if name != 'imurig' else '1×'} | "
                   f"{_ratio(err, live) if name != 'imurig' and live else '–'} |")
    if live is not None:
        out.append(f"| imurig (`causal4`, live) | – | – | {_g(live)} | – | 1× |")
    out.append("")
    notes = []
    per_round = r.get("imurig_speedup_per_round", {}).get("vqf")
    if per_round:
        notes.append(f"- Against vqf's C++ `updateBatch`, round by round on the same samples: `centred4` "
                     f"{per_round:.2f}× faster (offline batch, 1e6 samples)")
    by_size = r.get("centred4_speedup_vs_vqf_per_round", {})
    if "10000000" in by_size:
        notes[-1] += f", {by_size['10000000']:.2f}× at 1e7."
    elif notes:
        notes[-1] += "."
    notes.append("- What the coning lead means: the 4th-order schemes remove the drift that holding each rate over "
                 "the step (zero-order hold, what every peer does) makes under coning; `centred4` uses one sample "
                 "of look-ahead (offline only), `causal4` is what live and replay run. What it does not mean: on "
                 "real data (next table) the error is set by gyro bias and noise, and the scheme's lead over "
                 "zero-order hold shrinks to " + _lead_text(r) + ".")
    c10 = r.get("coning_final_error_deg_10Hz_1kHz")
    if c10:
        peers = [v for k, v in c10.items() if not k.startswith("imurig")]
        notes.append(f"- At 10 Hz coning sampled at 1 kHz: `centred4` {_g(c10.get('imurig'))}°, `causal4` "
                     f"{_g(c10.get('imurig_live'))}°, the peers {_g(min(peers))}–{_g(max(peers))}°.")
    out += notes + [""]
    return out


def _lead_text(r: dict) -> str:
    lead = r.get("centred4_lead_over_zoh")
    if not lead:
        return "little (see `imurig bench --only accuracy`)"
    return f"{min(lead.values()):.2f}–{max(lead.values()):.2f}× on the five BROAD trials"


def streaming_section(r: dict) -> list[str]:
    s = r.get("streaming_us_per_sample")
    if not s:
        return []
    out = ["### Live (causal) updates", "",
           "One sample at a time, every contender indexing the same numpy rows inside the timer and reading the "
           "orientation after each sample (synthetic motion, the integrator or filter alone, no decoding):", "",
           "| per-sample update | µs per sample | imurig `causal4` faster by (per round) |", "|---|---|---|"]
    ratios = s.get("imurig_speedup_per_round", {})
    work = s.get("work", {})
    for name, d in s.items():
        if isinstance(d, dict) and "median_us" in d:
            label = f"{name} ({work[name]})" if name in work else name
            out.append(f"| {label} | {d['median_us']:.3f} | {f'{ratios[name]:.2f}×' if name in ratios else '1×'} |")
    blocks = r.get("streaming_block_us_per_sample")
    if blocks:
        out += ["", "Blocks of 1–64 samples per call (what one serial read holds; the live stream calls the "
                "estimator once per read), µs per sample:", "",
                "| samples per call | imurig `update_block` | vqf `updateBatch` | imurig faster by (per round) | "
                "vqf, bias estimation off | imurig faster by (per round) |",
                "|---|---|---|---|---|---|"]
        for size, row in blocks.items():
            out.append(f"| {size} | {row['imurig_causal4']:.3f} | {_g(row.get('vqf'))} | "
                       f"{_g(row.get('imurig_speedup_per_round'))}× | {_g(row.get('vqf_no_bias'))} | "
                       f"{_g(row.get('imurig_speedup_per_round_vs_vqf_no_bias'))}× |")
    return out + [""]


def accuracy_section(r: dict) -> list[str]:
    table = r.get("broad_rmse_deg")
    if not table:
        return []
    methods = list(next(iter(table.values())))
    out = ["### Accuracy on real data (BROAD)", "",
           "Total RMSE (°) over the movement of every bundled BROAD trial; gyro-only methods start at the first "
           "valid optical orientation with the first rest phase's bias removed, vqf and fusion use the "
           "magnetometer (9D, BROAD's ENU frame). Real data, offline scoring; `zoh`/`centred4` is the 4th-order "
           "scheme's gain here.", "",
           "| trial | " + " | ".join(f"`{m}`" if m in ("zoh", "causal4", "centred4") else m for m in methods)
           + " | zoh / centred4 |", "|---" * (len(methods) + 2) + "|"]
    for short, row in table.items():
        name = r.get("broad_trials", {}).get(short, short).replace("_", " ")
        out.append(f"| {name} | " + " | ".join(f"{row[m]:.2f}" for m in methods)
                   + f" | {r['centred4_lead_over_zoh'][short]:.3f}× |")
    return out + [""]


def check_section(r: dict) -> list[str]:
    c = r.get("check_vs_qmt")
    if not c:
        return []
    out = ["### The accuracy check against qmt", "",
           "Known-truth cases from real BROAD data (IMU clock shifted, five noisy markers through a secret mount; "
           "median over the cases of the absolute error); both tools read the same two files inside the timer; "
           "qmt's `syncOptImu` + `alignOptImu` with `fast=True`, imurig's whole `check_one` (gyro only):", "",
           "| tool | clock error, ms | mount error, ° | wall time, s |", "|---|---|---|---|"]
    for tool, f in c.items():
        out.append(f"| {tool} | {f['clock_error_ms']:.2f} | {f['rotation_error_deg']:.3f} | {f['wall_s']:.2f} |")
    out += ["", "The clock error is against the applied shift: BROAD's own synchronisation was made with qmt's method, "
            "so qmt is measured against its own earlier answer, while imurig's norm correlation also carries the "
            "gyro's filter delay (4.2–4.6 ms on these trials).", ""]
    if r.get("check_vs_qmt_note"):
        out += [r["check_vs_qmt_note"], ""]
    return out


def joint_heading_section(r: dict) -> list[str]:
    if not r.get("joint_heading"):
        return []
    from imurig.cli.bench.joint_heading import markdown_text

    return ["### Joint heading against qmt's headingCorrection", "", markdown_text(r), ""]


def decode_section(r: dict) -> list[str]:
    d = r.get("decode_samples_per_s")
    if not d:
        return []
    mb = r.get("decode_mb_per_s", {})
    out = ["### Decoding", "", "Synthetic motion encoded by the drivers' encoders, fed in 256-byte reads (the "
           "decoder alone):", "", "| protocol | MB/s | k samples/s |", "|---|---|---|"]
    for p, v in d.items():
        out.append(f"| {p} | {mb.get(p, float('nan')):.1f} | {v / 1e3:.0f} |")
    out.append("")
    ext = r.get("decode_vs_external", {})
    for p, f in ext.items():
        if isinstance(f, dict):
            out.append(f"- {p} against x-io's own parser (`ximu3`, Rust, a Python callback per message, from a "
                       f"file): {'same samples' if f['agree'] else 'DIFFERENT samples'} ({f['ximu3_decoded']} of "
                       f"{f['messages']}), imurig {f['imurig_samples_per_s'] / 1e3:.0f} k samples/s, ximu3 "
                       f"{f['ximu3_samples_per_s'] / 1e3:.0f} k samples/s.")
    read = r.get("recording_read", {}).get("agrees_with_mcap_reader")
    if read:
        out.append(f"- Recordings: `read_recording` and the official `mcap` reader give "
                   f"{'the same' if read['agree'] else 'DIFFERENT'} messages ({read['messages_mcap']}).")
    return out + [""]


def view_section(r: dict) -> list[str]:
    fps = r.get("view_fps")
    out = []
    if fps:
        rebuild = r.get("rebuild_fps", {})
        out += ["### View and latency", "",
                "Frame rate of the ribbon view (update + render, offscreen 800×600, MSAA off, 1 kHz input) by "
                "trail length; the baseline is imurig's own first view, which rebuilt the full-resolution mesh "
                "every frame (not a peer):", "", "| trail samples | view fps | rebuild-every-frame baseline fps |",
                "|---|---|---|"]
        for n, v in fps.items():
            out.append(f"| {int(n):,} | {v:.0f} | {_g(rebuild.get(n))} |")
        out.append("")
    lines = []
    for key, label in (("latency_ms_window", "real window as `imurig live` opens it (full scene, 6 s trail)"),
                       ("latency_ms_window_lean", "real window, `--lean`"),
                       ("latency_ms", "offscreen, full scene (render ended)")):
        lat = r.get(key)
        if isinstance(lat, dict) and lat.get("runs") and "worst" in lat:
            each = " / ".join(", ".join(_g(v) for v in one_set) for one_set in lat["p99_each_run"])
            lines.append(f"| {label} | {_g(lat['median_of_runs'])} | **{_g(lat['worst']['p99'])}** | {each} | "
                         f"{_g(lat['frame_hz_worst'])}–{_g(lat['frame_hz_median'])} | "
                         f"{'yes' if lat.get('passes') else 'no'} |")
    if lines:
        first = r.get("latency_ms_window") or r.get("latency_ms") or {}
        sets, runs = first.get("sets", 1), first.get("runs", 1)
        out += ["Newest sample → frame: from the write to a pty of a 100 Hz Xsens message (each stamped with its "
                "index, read, recorded and posed as `imurig live` does by default) to the end of the first frame "
                "that shows it as its newest sample, paired by that index; 1024×768, MSAA off; "
                f"{sets} set(s) of {runs // max(1, sets)} runs of 4 s, the headline the worst run (goal: p99 < "
                "21.7 ms in every run):", "",
                "| window | median ms | worst run's p99 ms | p99 of each run (sets split by /) | fps worst–median "
                "| every run under the goal |", "|---|---|---|---|---|---|", *lines, ""]
    rep = r.get("replay_fps_full_body")
    if isinstance(rep, dict) and rep.get("each_run"):
        out += [f"The bundled {rep['sensors']}-IMU full-body replay (`{rep['scope'].split(', ')[0]}`) in its default "
                f"window ({rep['window']}) draws {_g(rep['worst'])} fps in the worst of {len(rep['each_run'])} runs "
                f"({', '.join(_g(v) for v in rep['each_run'])}; goal ≥ {rep['goal_fps']:.0f}).", ""]
    if r.get("latency_ms_window_note"):
        out += [r["latency_ms_window_note"], ""]
    return out


def pipeline_section(r: dict) -> list[str]:
    out = []
    if "sensors_1khz_no_loss" in r and r.get("pipeline_views"):
        views = r["pipeline_views"]
        runs = r.get("pipeline_runs_per_load", 1)
        d = views["default"]
        lean = views.get("lean")
        out += ["### Live capacity", "",
                f"The whole live pipeline ({r['pipeline_scope']}) kept **{r['sensors_1khz_no_loss']}** sensors at 1 "
                f"kHz with no sample lost and no view stall (≥ 30 fps median, no frame interval over 100 ms) in "
                f"every one of {runs} runs in the window `imurig live` opens by default "
                f"({d['sensors_1khz_median_run']} "
                "in the median run)" + (f"; with `--lean`, {lean['sensors_1khz_every_run']} in every run and "
                                        f"{lean['sensors_1khz_median_run']} in the median run" if lean else "") + ".",
                "", "Every run (frames/s, longest frame interval ms, CPU µs per sample):", "",
                "| view | sensors | every run | median run | fps | max interval ms | CPU µs per sample |",
                "|---|---|---|---|---|---|---|"]
        for v, per_view in views.items():
            for n, f in per_view["loads"].items():       # fps to 0.1: 29.6 fails the 30 a pass needs
                each = f["runs"]
                fps = ", ".join(f"{x['fps_median']:.1f}" for x in each)
                longest = ", ".join(str(round(x["frame_interval_ms"]["max"])) for x in each)
                cpu = ", ".join(str(round(x["cpu_us_per_sample"])) for x in each)
                out.append(f"| {v} | {n} | {'yes' if f['ok_every_run'] else 'no'} | "
                           f"{'yes' if f['ok_median_run'] else 'no'} | {fps} | {longest} | {cpu} |")
        prof = r.get("pipeline_profile")
        if prof:
            split = prof.get("cpu_split", {})
            out += ["", f"Where the time goes at {prof['sensors']} sensors, from a run of its own in the default "
                        f"window that also times the readers' decode and record calls one by one (it drew "
                        f"{prof['fps_median']:.1f} fps; CPU µs per sample, {prof['cpu_us_per_sample']:.0f} in all: "
                        f"{split.get('per_sample_work_us_per_sample')} in the readers, which grows with the samples, "
                        f"{split.get('per_frame_work_us_per_sample')} in the frames, "
                        f"{split.get('per_frame_work_ms_per_frame')} ms a frame):", "",
                    "| stage | µs per sample |", "|---|---|"]
            out += [f"| {k} | {v:.1f} |" for k, v in prof["stage_cpu_us_per_sample"].items()]
        out.append("")
    elif "sensors_1khz_no_loss" in r and r.get("pipeline_loads"):       # a run saved before issue 29: one run a load
        at_least = "at least " if r.get("pipeline_no_loss_at_every_load_tried") else ""
        out += ["### Live capacity", "",
                f"The whole live pipeline ({r['pipeline_scope']}) kept **{at_least}{r['sensors_1khz_no_loss']}** "
                "sensors at 1 kHz with no sample lost and no view stall (≥ 30 fps median, no frame interval over "
                "100 ms):", "",
                "| sensors | passes | no loss | fps | frame interval p99 ms | newest sample → screen ms | CPU µs per "
                "sample | CPU % of a core per sensor |",
                "|---|---|---|---|---|---|---|---|"]
        for n, f in r["pipeline_loads"].items():      # fps to 0.1: 29.6 fails the 30 a pass needs
            out.append(f"| {n} | {'yes' if f['ok'] else 'no'} | {'yes' if f['no_loss'] else 'no'} | "
                       f"{f['fps_median']:.1f} | "
                       f"{f['frame_interval_ms']['p99']:.0f} | {f['newest_sample_to_frame_ms']['median']:.0f} | "
                       f"{f['cpu_us_per_sample']:.0f} | {f['process_cpu_pct'] / f['sensors']:.0f} |")
        d = r.get("pipeline_default_view_1_sensor")
        if d:
            out += ["", f"The window as `imurig live` opens it by default (full scene, MSAA off) draws "
                        f"{d['fps_median']:.0f} fps with one sensor on this software renderer."]
        prof = r.get("pipeline_profile")
        if prof:
            out += ["", f"Where the time goes at {prof['sensors']} sensors, from a run of its own that also times the "
                        f"readers' decode and record calls one by one (it drew {prof['fps_median']:.1f} fps; CPU µs "
                        f"per sample, {prof['cpu_us_per_sample']:.0f} in all):", "", "| stage | µs per sample |",
                    "|---|---|"]
            out += [f"| {k} | {v:.1f} |" for k, v in prof["stage_cpu_us_per_sample"].items()]
        out.append("")
    elif r.get("pipeline_note"):
        out += ["### Live capacity", "", r["pipeline_note"], ""]
    if "reader_sensors_1khz_no_loss" in r:
        lat = r.get("reader_latency_ms", {})
        out += [f"The serial readers alone ({r.get('reader_scope', 'readers only')}) kept "
                f"{'at least ' if r.get('no_loss_at_every_load_tried') else ''}{r['reader_sensors_1khz_no_loss']} "
                f"sensors at 1 kHz (latency device → sample ready: median {lat.get('median')} ms, p99 "
                f"{lat.get('p99')} ms)."]
        if "udp_sensors_1khz_no_loss" in r:
            out[-1] += (f" Over loopback UDP in the same run ({r.get('udp_scope', '')}): "
                        f"{'at least ' if r.get('udp_no_loss_at_every_load_tried') else ''}"
                        f"{r['udp_sensors_1khz_no_loss']} (tried {r.get('udp_sensors_tried')}).")
        out.append("")
    return out


def markdown(r: dict) -> str:
    """The benchmark section (without its heading) from one ``imurig bench --json`` result."""
    parts = [machine_line(r), ""]
    for section in (integrate_section, streaming_section, accuracy_section, check_section, joint_heading_section,
                    decode_section, view_section, pipeline_section, reference_section):
        parts += section(r)
    for part, err in r.get("errors", {}).items():
        parts.append(f"- {part}: FAILED {err}")
    elapsed = {p: f.get("elapsed_s") for p, f in r.get("parts", {}).items()}
    if elapsed:
        parts.append("Run time per part (s): " + ", ".join(f"{p} {t}" for p, t in elapsed.items())
                     + f"; total {sum(t for t in elapsed.values() if t):.0f} s.")
    return "\n".join(parts).rstrip() + "\n"


def reference_section(r: dict) -> list[str]:
    """The live optical reference (``imurig bench --only reference``): latency of the reference channel and the
    live error's agreement with the offline check."""
    ref = r.get("reference_live")
    if not ref:
        return []
    out = ["### The live optical reference", ""]
    lat, agree = ref.get("latency_ms", {}), ref.get("agreement", {})
    if "median" in lat:
        out.append(f"Reference channel latency, mocap frame time -> drained into the view's frame (fake QTM on "
                   f"loopback through qtm-rt, 60 view frames/s, so up to 16.7 ms of it is the wait for the next "
                   f"frame): median {lat['median']:.1f} ms, p99 {lat['p99']:.1f} ms over {lat['view_frames']} view "
                   f"frames ({lat['frames']} mocap frames, {lat['dropped']} dropped).")
    elif lat:
        out.append(f"Reference channel latency: {lat.get('skipped') or lat.get('error')}.")
    if "rms_diff_deg" in agree:
        out.append(f"Live error against the offline check's over the same {agree['samples']} samples "
                   f"({agree['scope']}; online mount and world from {agree['first_error_after_s']:.1f} s on): RMS "
                   f"difference {agree['rms_diff_deg']:.2f}° (95% within {agree['p95_abs_diff_deg']:.2f}°); live "
                   f"RMS error {agree['live_rms_deg']:.2f}°, offline {agree['offline_rms_deg']:.2f}° (the offline "
                   f"world is one fit over the whole recording, the live one over the newest 20 s).")
    return out + [""]
