"""The ``avoid`` command. Subcommands import their packages lazily, so ``avoid --help`` is fast
and the core (``avoid/``) never imports the I/O packages at module level."""

from __future__ import annotations

import argparse
import importlib
import sys

from avoid.errors import RadarAvoidError


def _add_sim(sub) -> None:
    sim = sub.add_parser("sim", help="FMCW simulator: labelled datasets")
    simsub = sim.add_subparsers(dest="sim_command", metavar="{dataset}", required=True)
    ds = simsub.add_parser(
        "dataset", help="write a labelled dataset (profiles, labels, bins, meta)"
    )
    ds.add_argument("--scene", required=True, help="aisle | people | corridor-corner | dense-aisle")
    ds.add_argument("--frames", type=int, required=True, help="number of frames")
    ds.add_argument("--seed", type=int, required=True, help="random seed of the scene and noise")
    ds.add_argument("--out", required=True, help="output directory")
    ds.add_argument("--snr-db", type=float, default=None, help="receiver SNR (scene default)")
    ds.add_argument(
        "--label-snr-db",
        type=float,
        default=None,
        help="label every echo above this SNR (scene default)",
    )
    ds.add_argument(
        "--label-multipath",
        action="store_true",
        help="also label multipath images above the label SNR",
    )
    ds.add_argument(
        "--label-mode",
        choices=("echo", "peak", "observed"),
        default=None,
        help="echo: every echo above the label SNR; peak: significant peaks of the "
        "noise-free profile with a target echo; observed: every significant "
        "peak of the measured profile, whatever made it, as the paper's "
        "labeller saw it (default: the scene's; observed for dense-aisle, "
        "echo for the others)",
    )
    ds.add_argument(
        "--label-prominence-db",
        type=float,
        default=None,
        help="prominence a peak needs with --label-mode peak or observed (scene "
        "default, 3 dB but for dense-aisle)",
    )
    ds.add_argument(
        "--label-level-db",
        type=float,
        default=None,
        help="level re the profile's maximum a peak needs with --label-mode "
        "observed (scene default)",
    )
    ds.add_argument(
        "--label-jitter-db",
        type=float,
        default=None,
        help="std of the labeller's judgement error with --label-mode observed (scene default)",
    )
    ds.add_argument(
        "--frame-period-s", type=float, default=None, help="time between frames (default 1/30 s)"
    )
    ds.add_argument("--n-tx", type=int, default=None, help="TX antennas of the TDM-MIMO array")
    ds.add_argument(
        "--difficulty",
        type=float,
        default=None,
        help="clutter and obstacle density of the aisle scene (default 1, the scene "
        "calibrated to the paper's clutter statistics; 2 = twice as dense)",
    )
    ds.set_defaults(run="radar_driver.sim.dataset:run_cli")


def _add_roc(sub) -> None:
    roc = sub.add_parser("roc", help="ROC curves of detectors on labelled logs or datasets")
    roc.add_argument(
        "logs",
        nargs="*",
        metavar="LOG.mcap",
        help="labelled flight logs (or directories of them), scored together",
    )
    roc.add_argument("--profiles", help="profiles.npy [frames, bins]")
    roc.add_argument("--labels", help="labels.npy (object array of bin-index arrays)")
    roc.add_argument("--dataset", help="a dataset directory (profiles.npy + labels.npy)")
    roc.add_argument(
        "--detector",
        action="append",
        required=True,
        metavar="SPEC",
        help="detector spec, e.g. safa:D=9,train=10,guard=5 (repeatable)",
    )
    roc.add_argument("--tolerance", type=int, default=5, help="match tolerance in bins (default 5)")
    roc.add_argument(
        "--level",
        choices=("bin", "obstacle"),
        default="bin",
        help="bin: the paper's protocol (default); obstacle: detected runs become "
        "obstacles, scored one to one against the labels",
    )
    roc.add_argument("--json", metavar="OUT", help="write the ROC JSON here")
    roc.add_argument("--plot", metavar="OUT.png", help="draw the ROC curves to a PNG")
    roc.set_defaults(run="replay.roc:run_cli")


class _Parser(argparse.ArgumentParser):
    """argparse with the project's error style: one line on stderr, exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _add_probe(sub) -> None:
    pr = sub.add_parser("probe", help="read a few frames from a radar source and report")
    pr.add_argument(
        "source",
        help="sim:SCENE | ti-uart:CLI_PORT,DATA_PORT | ti-capture:FILE | "
        "dca1000[:key=value,...] | dca1000-file:PATH,cfg=FILE",
    )
    pr.add_argument("--frames", type=int, default=10, help="frames to read (default 10)")
    pr.add_argument(
        "--timeout",
        type=float,
        default=5.0,
        help="give up after this many seconds without a frame (default 5)",
    )
    pr.add_argument("--json", metavar="OUT", help="write the status and the frames as JSON")
    pr.set_defaults(run="radar_driver.probe:run_cli")


def _config_args(p) -> None:
    p.add_argument("--config", help="TOML config (systemd/avoid.toml documents every key)")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override a config key (repeatable)",
    )


def _add_service(sub) -> None:
    run = sub.add_parser("run", help="run the service: radar -> detector -> sectors -> MAVLink")
    _config_args(run)
    run.add_argument("--source", help="radar source spec (radar.source)")
    run.add_argument("--mavlink", help="pymavlink connection string (mavlink.url)")
    run.add_argument("--detector", help="detector spec (detector.spec)")
    run.add_argument(
        "--foxglove",
        action="store_const",
        const="true",
        help="serve the live view to Foxglove on ws://127.0.0.1:8765 (foxglove.enabled; "
        "the live extra)",
    )
    run.set_defaults(run="service.cli:run_cli")
    node = sub.add_parser("node", help="run one node of the pipeline as its own process (Zenoh)")
    node.add_argument("name", help="radar | detector | nlos | sectors | bridge | logger | router")
    _config_args(node)
    node.set_defaults(run="service.cli:node_cli")


def _add_logs(sub) -> None:
    rp = sub.add_parser(
        "replay",
        help="re-run detection, sectors and the MAVLink encoder on a "
        "log; compare with what was sent",
    )
    rp.add_argument("logs", nargs="+", metavar="LOG.mcap", help="log file(s) of one flight")
    rp.add_argument(
        "--detector",
        metavar="SPEC",
        help="detector spec (default: the one the log was recorded with)",
    )
    rp.add_argument("--config", help="TOML config (default: the config stored in the log)")
    rp.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override a config key (repeatable)",
    )
    rp.add_argument("--out", metavar="LOG2.mcap", help="write the replayed pipeline's log here")
    rp.add_argument("--json", metavar="OUT", help="write the per-frame comparison as JSON")
    rp.set_defaults(run="replay.replay:run_cli")
    rv = sub.add_parser("review", help="summary and plots of a flight log; --recover, --label")
    rv.add_argument("logs", nargs="*", metavar="LOG.mcap", help="log file(s) of one flight")
    rv.add_argument(
        "--out",
        help="output directory of the summary and plots (default: next to "
        "the log); with --recover or --label: the output .mcap",
    )
    rv.add_argument(
        "--at",
        metavar="T[,T...]",
        help="times [s from the start] of the polar sector-map plots (default: 4 evenly spaced)",
    )
    rv.add_argument("--json", metavar="OUT", help="also write the summary as JSON")
    rv.add_argument(
        "--recover",
        metavar="BAD.mcap",
        help="rebuild a readable, indexed log from a truncated one (into --out)",
    )
    rv.add_argument(
        "--label",
        metavar="LABELS",
        help="copy the log into --out with a labels channel: a labels.npy (one "
        "array of bin indexes per frame, in log order) or JSON {seq: [bins]}",
    )
    rv.set_defaults(run="replay.review:run_cli")


def _add_locate(sub) -> None:
    lo = sub.add_parser(
        "locate",
        help="locate moving targets out of line of sight from their "
        "multipath echoes (floor plan + complex profiles)",
    )
    lo.add_argument("logs", nargs="*", metavar="LOG.mcap", help="a log with per-antenna bins")
    lo.add_argument("--plan", required=True, help="floor plan TOML (avoid/multipath/plan.py)")
    lo.add_argument("--dataset", help="a dataset directory with bins.npy (and meta.json)")
    lo.add_argument(
        "--method",
        choices=("mpf", "slc"),
        default="mpf",
        help="multipath matched filter (default) or square-law combiner",
    )
    lo.add_argument("--pfa", type=float, default=1e-3, help="false-alarm rate per cell")
    lo.add_argument(
        "--block",
        type=int,
        default=8,
        help="frames per block of fixed-echo rejection (1: none; default 8)",
    )
    lo.add_argument("--peaks", type=int, default=3, help="local maxima reported per frame")
    lo.add_argument("--json", metavar="OUT", help="write the detections of every frame")
    lo.add_argument(
        "--plot",
        metavar="OUT.png",
        help="draw the T-level map of the frame with the clearest detection",
    )
    lo.set_defaults(run="replay.locate:run_cli")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="avoid", description="Radar obstacle avoidance for drones (radar-avoid).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _add_sim(sub)
    _add_roc(sub)
    _add_probe(sub)
    _add_service(sub)
    _add_logs(sub)
    _add_locate(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    module_name, _, fn_name = args.run.partition(":")
    try:
        fn = getattr(importlib.import_module(module_name), fn_name)
        return int(fn(args) or 0)
    except RadarAvoidError as exc:
        print(f"avoid {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        print(f"avoid {args.command}: error: {exc.filename or exc}: no such file", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
