"""An aircraft as data: a JSBSim model of the installed jsbsim package, patched at run time.

A folder ``aircraft/<name>/`` (or one on ``$FDDFLIGHT_AIRCRAFT_PATH``, see
:mod:`fddflight.scenario.aircraft`) names the bundled JSBSim model it patches (never
committed here) and holds everything that differs per aircraft: ``patch.yaml`` (which
FCS output to redirect, MAC, payload stations, fuel, configuration), ``actuator.yaml``
(surface limits, servo-control and hinge-moment data), ``control.yaml`` (control-law
gains) and ``limits.yaml`` (physical limits for scenario validation). The patch
drives the elevator from Python after trim through a switch, removes sockets and adds
two payload point masses. The built model is cached under a key made of the jsbsim
version and the hash of the patch file and of this module, so a change rebuilds it.

Examples
--------
>>> from fddflight.plant.aircraft import build_aircraft, load_patch
>>> root = build_aircraft("fdd737")              # doctest: +SKIP
>>> (root / "aircraft" / "fdd737" / "fdd737.xml").exists()   # doctest: +SKIP
True
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from fddflight.plant.actuator import ActuatorParams, load_actuator_params
from fddflight.plant.control import ControlGains, load_gains
from fddflight.plant.hinge import HingeModel, load_hinge_model
from fddflight.scenario.aircraft import aircraft_dir, read_mapping

os.environ.setdefault("JSBSIM_DEBUG", "0")  # else JSBSim prints its banner per FGFDMExec
import jsbsim  # noqa: E402

LBS_PER_KG = 2.2046226218
KG_PER_T = 1000.0


@dataclass(frozen=True)
class PayloadStation:
    """A payload point mass location in the structural frame (inches)."""

    x_in: float
    y_in: float
    z_in: float


#: the configuration items every aircraft holds fixed, and their trace columns
CONFIGURATION_ITEMS: tuple[tuple[str, str], ...] = (
    ("gear", "gear_pos_norm"),
    ("flaps", "flap_pos_norm"),
    ("speedbrake", "speedbrake_pos_norm"),
)


@dataclass(frozen=True)
class ConfigurationItem:
    """A retractable device held at ``value``: JSBSim command and position properties."""

    name: str
    column: str
    command: str
    position: str
    value: float


@dataclass(frozen=True)
class AircraftPatch:
    """The validated content of ``aircraft/<name>/patch.yaml``."""

    name: str
    base_model: str
    pitch_channel: str
    elevator_component: str
    fcs_output: str
    external_input: str
    select: str
    elevator_limits_deg: tuple[float, float]
    aileron_deg_per_norm: float
    mac_chord_in: float
    lemac_in: float
    forward: PayloadStation
    aft: PayloadStation
    fuel_lbs: tuple[float, ...]
    strip: tuple[str, ...]
    configuration: tuple[ConfigurationItem, ...]
    digest: str

    def cg_station_in(self, cg_mac: float) -> float:
        """Longitudinal CG station (in) for a CG in percent of the MAC."""
        return self.lemac_in + cg_mac / 100.0 * self.mac_chord_in

    def cg_mac(self, x_cg_in: float) -> float:
        """CG in percent of the MAC for a longitudinal station (in)."""
        return 100.0 * (x_cg_in - self.lemac_in) / self.mac_chord_in


class AircraftDataError(ValueError):
    """The project's aircraft data file is malformed."""


def _require(mapping: dict, key: str, path: Path, prefix: str = ""):
    if not isinstance(mapping, dict) or key not in mapping:
        raise AircraftDataError(f"{path}: {prefix}{key}: missing")
    return mapping[key]


@lru_cache(maxsize=16)
def load_patch(name: str) -> AircraftPatch:
    """Load and check ``<aircraft folder>/patch.yaml`` (and its actuator's surface limits).

    Raises
    ------
    AircraftDataError
        One line naming the file and the key when the file is malformed.
    """
    folder = aircraft_dir(name)
    path = folder / "patch.yaml"
    raw_bytes = path.read_bytes()
    data = read_mapping(path, AircraftDataError, "a mapping", raw=raw_bytes)
    known = {
        "base_model",
        "name",
        "elevator",
        "aileron",
        "mac",
        "payload",
        "fuel_lbs",
        "strip",
        "configuration",
    }
    unknown = set(data) - known
    if unknown:
        raise AircraftDataError(f"{path}: {sorted(unknown)[0]}: unknown key")
    elev = _require(data, "elevator", path)
    if str(_require(data, "name", path)) != name:
        raise AircraftDataError(f"{path}: name: {data['name']!r} is not the folder's name {name!r}")
    aileron = _require(data, "aileron", path)
    actuator = load_actuator_params(folder / "actuator.yaml")
    mac = _require(data, "mac", path)
    payload = _require(data, "payload", path)

    def station(key: str) -> PayloadStation:
        s = _require(payload, key, path, "payload.")
        return PayloadStation(
            *(float(_require(s, k, path, f"payload.{key}.")) for k in ("x_in", "y_in", "z_in"))
        )

    config = _require(data, "configuration", path)
    if not isinstance(config, dict):
        raise AircraftDataError(f"{path}: configuration: expected a mapping")
    for key in config:
        if key not in dict(CONFIGURATION_ITEMS):
            raise AircraftDataError(f"{path}: configuration.{key}: unknown key")

    def item(key: str, column: str) -> ConfigurationItem:
        c = _require(config, key, path, "configuration.")
        pre = f"configuration.{key}."
        unknown = set(c) - {"command", "position", "value"} if isinstance(c, dict) else ()
        if unknown:
            raise AircraftDataError(f"{path}: {pre}{sorted(unknown)[0]}: unknown key")
        return ConfigurationItem(
            key,
            column,
            str(_require(c, "command", path, pre)),
            str(_require(c, "position", path, pre)),
            float(_require(c, "value", path, pre)),
        )

    source = Path(__file__).read_bytes()
    return AircraftPatch(
        name=str(_require(data, "name", path)),
        base_model=str(_require(data, "base_model", path)),
        pitch_channel=str(_require(elev, "channel", path, "elevator.")),
        elevator_component=str(_require(elev, "component", path, "elevator.")),
        fcs_output=str(_require(elev, "fcs_output", path, "elevator.")),
        external_input=str(_require(elev, "external_input", path, "elevator.")),
        select=str(_require(elev, "select", path, "elevator.")),
        elevator_limits_deg=(actuator.x_min_deg, actuator.x_max_deg),
        aileron_deg_per_norm=float(_require(aileron, "deg_per_norm", path, "aileron.")),
        mac_chord_in=float(_require(mac, "chord_in", path, "mac.")),
        lemac_in=float(_require(mac, "lemac_in", path, "mac.")),
        forward=station("forward"),
        aft=station("aft"),
        fuel_lbs=tuple(float(v) for v in _require(data, "fuel_lbs", path)),
        strip=tuple(str(v) for v in data.get("strip", ())),
        configuration=tuple(item(k, col) for k, col in CONFIGURATION_ITEMS),
        digest=hashlib.sha256(raw_bytes + source).hexdigest()[:16],
    )


def _patch_xml(tree: ET.ElementTree, patch: AircraftPatch) -> None:
    root = tree.getroot()
    root.set("name", patch.name)
    for tag in patch.strip:
        for element in root.findall(tag):
            root.remove(element)

    # Pitch channel: rename the FCS output and put the source switch after it.
    fcs = root.find("flight_control")
    pitch = next((c for c in fcs.findall("channel") if c.get("name") == patch.pitch_channel), None)
    if pitch is None:
        raise AircraftDataError(
            f"elevator.channel: the base model {patch.base_model} has no FCS channel "
            f"{patch.pitch_channel!r}"
        )
    components = list(pitch)
    control = next((c for c in components if c.get("name") == patch.elevator_component), None)
    output = control.find("output") if control is not None else None
    if output is None or output.text.strip() != "fcs/elevator-pos-rad":
        raise AircraftDataError(
            f"elevator.component: no component {patch.elevator_component!r} writing "
            f"fcs/elevator-pos-rad in channel {patch.pitch_channel!r} of {patch.base_model}"
        )
    output.text = patch.fcs_output
    switch = ET.Element("switch", name="Elevator Source")
    ET.SubElement(switch, "default", value=patch.fcs_output)
    test = ET.SubElement(switch, "test", logic="AND", value=patch.external_input)
    test.text = f"{patch.select} GE 0.5"
    ET.SubElement(switch, "output").text = "fcs/elevator-pos-rad"
    pitch.insert(components.index(control) + 1, switch)
    # Declare the Python-written properties so they exist before the first run.
    for index, prop in enumerate((patch.external_input, patch.select)):
        decl = ET.Element("property", value="0")
        decl.text = prop
        fcs.insert(index, decl)

    # Payload point masses (weights set at run time through
    # inertia/pointmass-weight-lbs[i]).
    mass_balance = root.find("mass_balance")
    for label, st in (("payload-forward", patch.forward), ("payload-aft", patch.aft)):
        pm = ET.SubElement(mass_balance, "pointmass", name=label)
        ET.SubElement(pm, "weight", unit="LBS").text = "0.0"
        loc = ET.SubElement(pm, "location", unit="IN")
        for axis, value in zip("xyz", (st.x_in, st.y_in, st.z_in), strict=True):
            ET.SubElement(loc, axis).text = f"{value:.3f}"

    # Fixed fuel load.
    tanks = root.find("propulsion").findall("tank")
    if len(tanks) != len(patch.fuel_lbs):
        raise AircraftDataError(
            f"fuel_lbs: {len(patch.fuel_lbs)} values for {len(tanks)} tanks of the base model"
        )
    for tank, fuel in zip(tanks, patch.fuel_lbs, strict=True):
        tank.find("contents").text = f"{fuel:.1f}"


def default_cache_dir() -> Path:
    """``$FDDFLIGHT_CACHE`` or ``~/.cache/fddflight``."""
    env = os.environ.get("FDDFLIGHT_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "fddflight"


def build_aircraft(name: str, cache_dir: Path | None = None) -> Path:
    """Build (once) and return a JSBSim root directory holding the patched aircraft.

    The root holds ``aircraft/<name>/<name>.xml`` and links to the installed jsbsim
    package's ``engine`` and ``systems`` folders. Concurrent builders are safe: the
    model is written to a temporary folder and renamed into place.
    """
    patch = load_patch(name)
    key = f"{name}-jsbsim{jsbsim.__version__}-{patch.digest}"
    root = (cache_dir or default_cache_dir()) / "aircraft" / key
    if (root / "aircraft" / name / f"{name}.xml").is_file():
        return root
    jsb_root = Path(jsbsim.get_default_root_dir())
    source = jsb_root / "aircraft" / patch.base_model / f"{patch.base_model}.xml"
    tree = ET.parse(source)
    try:
        _patch_xml(tree, patch)
    except AircraftDataError as exc:
        raise AircraftDataError(f"{aircraft_dir(name) / 'patch.yaml'}: {exc}") from None
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=root.parent))
    try:
        (tmp / "aircraft" / name).mkdir(parents=True)
        tree.write(tmp / "aircraft" / name / f"{name}.xml", encoding="utf-8", xml_declaration=True)
        for sub in ("engine", "systems"):
            os.symlink(jsb_root / sub, tmp / sub, target_is_directory=True)
        try:
            os.rename(tmp, root)
        except OSError:  # another process won the race: use its copy
            if not (root / "aircraft" / name / f"{name}.xml").is_file():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return root


def create_fdm(
    name: str, dt: float = 1.0 / 120.0, cache_dir: Path | None = None
) -> jsbsim.FGFDMExec:
    """A fresh, silent FGFDMExec with the patched aircraft loaded."""
    root = build_aircraft(name, cache_dir)
    fdm = jsbsim.FGFDMExec(str(root), None)
    fdm.set_debug_level(0)
    fdm.set_dt(dt)
    if not fdm.load_model(name):
        raise RuntimeError(f"JSBSim could not load the patched model {name} from {root}")
    # Writing an unknown property silently creates it: check the data's names once.
    patch = load_patch(name)
    pm = fdm.get_property_manager()
    names = [patch.external_input, patch.select]
    names += [p for c in patch.configuration for p in (c.command, c.position)]
    missing = [n for n in names if not pm.hasNode(n)]
    if missing:
        raise AircraftDataError(
            f"{aircraft_dir(name) / 'patch.yaml'}: property {missing[0]!r} does not "
            f"exist in the model {patch.base_model}"
        )
    return fdm


@dataclass(frozen=True)
class Aircraft:
    """Everything the plant needs of one aircraft folder, loaded and checked."""

    name: str
    patch: AircraftPatch
    actuator: ActuatorParams
    hinge: HingeModel
    gains: ControlGains


@lru_cache(maxsize=16)
def load_aircraft(name: str) -> Aircraft:
    """Load aircraft ``name``: patch, actuator and hinge data, control-law gains."""
    folder = aircraft_dir(name)
    return Aircraft(
        name=name,
        patch=load_patch(name),
        actuator=load_actuator_params(folder / "actuator.yaml"),
        hinge=load_hinge_model(folder / "actuator.yaml"),
        gains=load_gains(folder / "control.yaml"),
    )
