"""A ctypes binding to the Embree 4 library shipped inside the embreex wheel.

embreex copies geometry element by element and cannot refit a BVH, so a posed
body would cost a full scene build per frame. Here the vertex buffer is shared
with a numpy array: a new pose is written into it in place and the scene is
re-committed with RTC_BUILD_QUALITY_REFIT, which only refits the bounding boxes.

Choices measured on the 2-core machine (benchmarks/simulate_bench.py):
- Refit happens only with the scene at RTC_BUILD_QUALITY_LOW plus the DYNAMIC
  flag (Embree's two-level builder); at MEDIUM every commit rebuilt the BVH
  (12 ms instead of 0.3-0.6 ms for a 20k-face mesh).
- Rays are traced 16 at a time with `rtcIntersect16` (Embree 4 has no stream
  API): about 12x the rays/s of a ctypes loop over `rtcIntersect1`. Packets are
  laid out in one numpy buffer, so the only per-packet Python work is one call.
  Packets of 8 or 4 rays took 1.3x and 2x as long on a frame's ~100 rays (a
  call costs more than idle lanes); RTC_RAY_QUERY_FLAG_COHERENT changed nothing.
- A culled frame casts ~100 rays, where the fixed cost of a query is as large as
  the traversal. Per batch size the views, gather indices and ctypes arguments
  are built once, so a query is two staging copies, one copy into the packets,
  one ctypes call per packet and one gather of t/geomID/primID (plus one masked
  copy for a finite tfar): ~1 us per numpy call on this machine.
- `compact=True` sets RTC_SCENE_FLAG_COMPACT: leaves index the shared vertex buffer
  instead of holding copies of the triangles, so a refit only recomputes bounds
  (0.11 ms instead of 0.37 ms for the 27k-face free body) but traversal is ~35 %
  slower. It pays while a refit serves fewer than ~9000 rays, as in a culled scan.
- RTC_SCENE_FLAG_ROBUST is off: it cost 35 % of the traversal time.
- With the compiled helper simulate/_cast.c (built by the package's install) a query
  is one call: the packets are filled, traced and read back in C, which leaves the
  traversal as nearly all of a frame's cast. Without it, the numpy path below.
"""

from __future__ import annotations

import ctypes
import glob
import os
from functools import lru_cache

import numpy as np

from simulate.compiled import helper

_cast = helper("intersect16")

# Enum values from Embree 4's public headers (rtcore_common.h, rtcore_buffer.h, ...).
_RTC_BUFFER_TYPE_INDEX = 0
_RTC_BUFFER_TYPE_VERTEX = 1
_RTC_FORMAT_UINT3 = 0x5003
_RTC_FORMAT_FLOAT3 = 0x9003
_RTC_GEOMETRY_TYPE_TRIANGLE = 0
_RTC_BUILD_QUALITY_LOW = 0
_RTC_BUILD_QUALITY_REFIT = 3
_RTC_SCENE_FLAG_DYNAMIC = 1
_RTC_SCENE_FLAG_COMPACT = 2
INVALID_ID = 0xFFFFFFFF

# RTCRayHit16 is struct-of-arrays, 16 lanes of 4 bytes per field, 64-byte aligned.
# Ray fields: org_x org_y org_z tnear dir_x dir_y dir_z time tfar mask id flags;
# hit fields: Ng_x Ng_y Ng_z u v primID geomID instID[1] (+ instPrimID[1] when
# the library is built with instance arrays). 24 rows leave room for either.
_LANES = 16
_ROWS = 24
_PACKET_BYTES = _ROWS * _LANES * 4
_ORG, _TNEAR, _DIR, _TFAR, _MASK = 0, 3, 4, 8, 9
_PRIM, _GEOM = 17, 18
# What a miss reads as in the uint32 rows tfar and geomID: float32 inf and INVALID_ID.
_INF_BITS = np.float32(np.inf).view(np.uint32)
_MISS_BITS = np.array([[_INF_BITS], [0xFFFFFFFF]], np.uint32)
# Cached query plans (one per batch size) before the cache is cleared.
_MAX_PLANS = 512
# RTCRayHit (single ray): 48-byte ray + hit (Ng, u, v, primID, geomID, instID...);
# geomID is word 18 (12 ray words + Ng, u, v + primID).
_RAYHIT1_FLOATS = 32
_GEOM1 = 18


class EmbreeError(RuntimeError):
    """The Embree library is missing or reported an error."""


def _library_path() -> str:
    env = os.environ.get("LIDARCAP_EMBREE_LIB")
    if env:
        return env
    try:
        import embreex
    except ImportError as exc:  # pragma: no cover - embreex is a core dependency
        raise EmbreeError("embreex is not installed; it ships the Embree 4 library") from exc
    site = os.path.dirname(os.path.dirname(embreex.__file__))
    found = sorted(glob.glob(os.path.join(site, "embreex.libs", "libembree4*.so*"))
                   + glob.glob(os.path.join(site, "embreex", "*embree4*.dll"))
                   + glob.glob(os.path.join(site, "embreex", ".dylibs", "libembree4*.dylib")))
    if not found:
        raise EmbreeError(f"no libembree4 found beside embreex in {site}; "
                          "set LIDARCAP_EMBREE_LIB to the library path")
    return found[0]


@lru_cache(maxsize=1)
def _lib() -> ctypes.CDLL:
    lib = ctypes.CDLL(_library_path())
    vp, u32, sz = ctypes.c_void_p, ctypes.c_uint, ctypes.c_size_t
    sigs = {
        "rtcNewDevice": (vp, [ctypes.c_char_p]),
        "rtcReleaseDevice": (None, [vp]),
        "rtcGetDeviceError": (ctypes.c_int, [vp]),
        "rtcNewScene": (vp, [vp]),
        "rtcReleaseScene": (None, [vp]),
        "rtcSetSceneFlags": (None, [vp, ctypes.c_int]),
        "rtcSetSceneBuildQuality": (None, [vp, ctypes.c_int]),
        "rtcCommitScene": (None, [vp]),
        "rtcNewGeometry": (vp, [vp, ctypes.c_int]),
        "rtcReleaseGeometry": (None, [vp]),
        "rtcSetSharedGeometryBuffer": (None, [vp, ctypes.c_int, u32, ctypes.c_int, vp, sz, sz, sz]),
        "rtcUpdateGeometryBuffer": (None, [vp, ctypes.c_int, u32]),
        "rtcSetGeometryBuildQuality": (None, [vp, ctypes.c_int]),
        "rtcCommitGeometry": (None, [vp]),
        "rtcAttachGeometry": (u32, [vp, vp]),
        "rtcIntersect1": (None, [vp, vp, vp]),
        "rtcIntersect16": (None, [vp, vp, vp, vp]),
    }
    for name, (res, args) in sigs.items():
        fn = getattr(lib, name)
        fn.restype = res
        fn.argtypes = args
    return lib


@lru_cache(maxsize=1)
def _intersect16() -> ctypes._CFuncPtr:
    """rtcIntersect16 for the per-packet calls, the ctypes call with the least overhead
    (0.25 us instead of 0.38 us): no argtypes, as it gets prebuilt c_void_p objects,
    and through PyDLL, which keeps the GIL instead of releasing and retaking it
    around a call of a microsecond."""
    fn = ctypes.PyDLL(_lib()._name)["rtcIntersect16"]
    fn.restype = None
    return fn


def _aligned_empty(nbytes: int, align: int = 64) -> np.ndarray:
    """A uint8 array of `nbytes` whose data pointer is `align`-byte aligned."""
    raw = np.empty(nbytes + align, dtype=np.uint8)
    offset = (-raw.ctypes.data) % align
    return raw[offset:offset + nbytes]


class Device:
    """An Embree device. One thread: callers parallelise over frames, not rays."""

    def __init__(self, config: str = "threads=1,set_affinity=0"):
        self._lib = _lib()
        self.handle = self._lib.rtcNewDevice(config.encode())
        if not self.handle:
            raise EmbreeError(f"rtcNewDevice({config!r}) failed")

    def check(self, what: str) -> None:
        code = self._lib.rtcGetDeviceError(self.handle)
        if code:
            raise EmbreeError(f"Embree error {code} in {what}")

    def close(self) -> None:
        if self.handle:
            self._lib.rtcReleaseDevice(self.handle)
            self.handle = None

    def __del__(self):
        self.close()


@lru_cache(maxsize=1)
def default_device() -> Device:
    return Device()


class Scene:
    """Triangle meshes in one Embree scene; dynamic meshes are refit in place."""

    def __init__(self, device: Device | None = None, compact: bool = False):
        """compact: leaves index the vertex buffer (cheap refits, slower traversal)."""
        self.device = device or default_device()
        self._lib = self.device._lib
        self.handle = self._lib.rtcNewScene(self.device.handle)
        self._lib.rtcSetSceneFlags(self.handle, _RTC_SCENE_FLAG_DYNAMIC
                                   | (_RTC_SCENE_FLAG_COMPACT if compact else 0))
        self._lib.rtcSetSceneBuildQuality(self.handle, _RTC_BUILD_QUALITY_LOW)
        self._geoms: list[int] = []          # geometry handles, index = geomID
        self._vertex_buffers: list[np.ndarray] = []
        self._index_buffers: list[np.ndarray] = []
        # _valid[k] enables the first k lanes of a packet (-1 = active lane).
        self._valid = _aligned_empty((_LANES + 1) * _LANES * 4).view(np.int32).reshape(_LANES + 1, _LANES)
        self._valid[:] = np.where(np.arange(_LANES)[None, :] < np.arange(_LANES + 1)[:, None], -1, 0)
        self._valid_args = [ctypes.c_void_p(self._valid.ctypes.data + 4 * _LANES * k)
                            for k in range(_LANES + 1)]
        self._intersect16 = _intersect16()
        self._intersect16_addr = ctypes.cast(self._intersect16, ctypes.c_void_p).value
        self._scene_arg = ctypes.c_void_p(self.handle)
        self._packets = _aligned_empty(0)
        self._reserve(64)
        self._dirty = True
        self.device.check("rtcNewScene")

    def add_mesh(self, vertices: np.ndarray, faces: np.ndarray, dynamic: bool = False) -> int:
        """Attach a triangle mesh and return its geometry id (0, 1, ... in order)."""
        vertices = np.asarray(vertices, dtype=np.float64)
        faces = np.asarray(faces)
        # Embree reads vertices with 16-byte loads: one padding vertex past the end.
        vbuf = np.zeros((len(vertices) + 1, 3), dtype=np.float32)
        vbuf[:-1] = vertices
        ibuf = np.ascontiguousarray(faces, dtype=np.uint32)
        lib = self._lib
        geom = lib.rtcNewGeometry(self.device.handle, _RTC_GEOMETRY_TYPE_TRIANGLE)
        lib.rtcSetSharedGeometryBuffer(geom, _RTC_BUFFER_TYPE_VERTEX, 0, _RTC_FORMAT_FLOAT3,
                                       vbuf.ctypes.data, 0, 12, len(vertices))
        lib.rtcSetSharedGeometryBuffer(geom, _RTC_BUFFER_TYPE_INDEX, 0, _RTC_FORMAT_UINT3,
                                       ibuf.ctypes.data, 0, 12, len(ibuf))
        if dynamic:
            lib.rtcSetGeometryBuildQuality(geom, _RTC_BUILD_QUALITY_REFIT)
        lib.rtcCommitGeometry(geom)
        geom_id = lib.rtcAttachGeometry(self.handle, geom)
        self.device.check("add_mesh")
        if geom_id != len(self._geoms):
            raise EmbreeError(f"unexpected geometry id {geom_id}")
        self._geoms.append(geom)
        self._vertex_buffers.append(vbuf)
        self._index_buffers.append(ibuf)
        self._dirty = True
        return geom_id

    def num_vertices(self, geom_id: int) -> int:
        return len(self._vertex_buffers[geom_id]) - 1

    def set_vertices(self, geom_id: int, vertices: np.ndarray) -> None:
        """Move the vertices of a mesh (same count); the next query refits."""
        vbuf = self.vertex_buffer(geom_id)
        if vertices.shape != vbuf.shape:
            raise ValueError(f"expected vertices of shape {vbuf.shape}, got {vertices.shape}")
        vbuf[:] = vertices
        self.vertices_changed(geom_id)

    def vertex_buffer(self, geom_id: int) -> np.ndarray:
        """The (V,3) float32 vertex array Embree reads; write it, then call `vertices_changed`."""
        return self._vertex_buffers[geom_id][:-1]

    def vertices_changed(self, geom_id: int) -> None:
        geom = self._geoms[geom_id]
        self._lib.rtcUpdateGeometryBuffer(geom, _RTC_BUFFER_TYPE_VERTEX, 0)
        self._lib.rtcCommitGeometry(geom)
        self._dirty = True

    def commit(self) -> None:
        if self._dirty:
            self._lib.rtcCommitScene(self.handle)
            self.device.check("rtcCommitScene")
            self._dirty = False

    def _reserve(self, npk: int) -> None:
        """Room for `npk` packets."""
        have = len(self._packets) // _PACKET_BYTES
        if have >= npk:
            return
        have = max(npk, 2 * have)
        self._packets = _aligned_empty(have * _PACKET_BYTES)
        self._packets_u = self._packets.view(np.uint32)
        self._packets_u[:] = 0
        # Ray-major staging of the packet rows org_x..geomID, so one strided copy per query
        # resets every field Embree reads or writes: tfar and geomID (INVALID_ID, which a
        # miss keeps) as well as the origins and directions written here per query.
        self._stage = np.zeros((have * _LANES, _GEOM + 1), np.float32)
        self._stage.view(np.uint32)[:, [_MASK, _GEOM]] = INVALID_ID
        self._stage_span: tuple[float, float] | None = None     # (tnear, tfar) staged
        base = self._packets.ctypes.data
        self._packet_args = [ctypes.c_void_p(base + k * _PACKET_BYTES) for k in range(have)]
        self._plans: dict[int, tuple] = {}

    def _plan(self, n: int) -> tuple:
        """The views, indices and call arguments of an `n`-ray query, built once per batch
        size: per query, slicing and pointer conversion cost about as much as the copies."""
        npk = (n + _LANES - 1) // _LANES
        self._reserve(npk)
        if len(self._plans) >= _MAX_PLANS:
            self._plans.clear()
        stage = self._stage
        # Ray i sits in packet i // 16, lane i % 16. Lanes past n hold stale rays: the last
        # packet's valid mask skips them.
        ray = np.arange(n)
        lane = (ray // _LANES) * (_ROWS * _LANES) + ray % _LANES
        out = lane + _LANES * np.array([[_TFAR], [_GEOM], [_PRIM]])
        # The arguments of each rtcIntersect16 call (valid mask, scene, packet, no args).
        calls = [(self._valid_args[_LANES], self._scene_arg, a, None) for a in self._packet_args[:npk - 1]]
        calls.append((self._valid_args[n - (npk - 1) * _LANES], self._scene_arg, self._packet_args[npk - 1], None))
        plan = self._plans[n] = (
            stage[:n, _ORG:_ORG + 3], stage[:n, _DIR:_DIR + 3],
            self._packets_u.reshape(-1, _ROWS, _LANES)[:npk, :_GEOM + 1],
            stage.view(np.uint32)[:npk * _LANES].reshape(npk, _LANES, _GEOM + 1).transpose(0, 2, 1),
            out, calls)
        return plan

    def intersect(self, origins: np.ndarray, dirs: np.ndarray, tnear: float = 0.0,
                  tfar: float = np.inf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First hits of rays (N,3) along [tnear, tfar], traced in packets of 16.

        Returns t (N,) float32 (inf for a miss), geom_id (N,) uint32 (INVALID_ID
        for a miss) and prim_id (N,) uint32 (0 for a miss).
        """
        if self._dirty:
            self.commit()
        n = len(origins)
        if n == 0:
            return np.empty(0, np.float32), np.empty(0, np.uint32), np.empty(0, np.uint32)
        if _cast is None:
            return self.intersect_numpy(origins, dirs, tnear, tfar)
        res = np.empty((3, n), np.uint32)
        _cast.intersect16(self._intersect16_addr, self.handle, np.ascontiguousarray(origins, np.float64),
                          np.ascontiguousarray(dirs, np.float64), tnear, tfar, res)
        return res[0].view(np.float32), res[1], res[2]

    def intersect_numpy(self, origins: np.ndarray, dirs: np.ndarray, tnear: float = 0.0,
                        tfar: float = np.inf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`intersect` without the compiled helper: the packets staged with numpy."""
        if self._dirty:
            self.commit()
        n = len(origins)
        if n == 0:
            return np.empty(0, np.float32), np.empty(0, np.uint32), np.empty(0, np.uint32)
        plan = self._plans.get(n) or self._plan(n)
        org, dir_, packets, staged, out, calls = plan
        org[...] = origins
        dir_[...] = dirs
        if (tnear, tfar) != self._stage_span:
            stage = self._stage
            stage[:, _TNEAR], stage[:, _TFAR] = self._stage_span = (tnear, tfar)
            self._tfar_bits = np.float32(tfar).view(np.uint32)
            self._finite_tfar = bool(self._tfar_bits != _INF_BITS)
        packets[...] = staged
        fn = self._intersect16
        for args in calls:
            fn(*args)
        # Embree writes tfar and the hit fields only on a hit: a miss keeps tfar as set
        # and geomID = INVALID_ID. One gather copies t, geomID and primID out.
        res = self._packets_u[out]
        if self._finite_tfar:
            # t = tfar reads as a miss, as Embree may return a hit rounded up to tfar.
            np.copyto(res[:2], _MISS_BITS, where=res[0] >= self._tfar_bits)
        return res[0].view(np.float32), res[1], res[2]

    def intersect_one_by_one(self, origins: np.ndarray, dirs: np.ndarray, tnear: float = 0.0,
                             tfar: float = np.inf):
        """Same as `intersect` with one `rtcIntersect1` call per ray (for benchmarks)."""
        self.commit()
        n = len(origins)
        rh = _aligned_empty(_RAYHIT1_FLOATS * 4, 16)
        f = rh.view(np.float32)
        u = rh.view(np.uint32)
        t = np.full(n, np.inf, dtype=np.float32)
        geom = np.full(n, INVALID_ID, dtype=np.uint32)
        prim = np.zeros(n, dtype=np.uint32)
        fn, scene, ptr = self._lib.rtcIntersect1, self.handle, rh.ctypes.data
        o32 = np.asarray(origins, np.float32)
        d32 = np.asarray(dirs, np.float32)
        for i in range(n):
            f[0:3] = o32[i]
            f[3] = tnear
            f[4:7] = d32[i]
            f[7] = 0.0
            f[8] = tfar
            u[9] = INVALID_ID
            u[10:12] = 0
            u[_GEOM1] = INVALID_ID
            fn(scene, ptr, None)
            if u[_GEOM1] != INVALID_ID:
                t[i] = f[8]
                geom[i] = u[_GEOM1]
                prim[i] = u[_GEOM1 - 1]
        return t, geom, prim

    def close(self) -> None:
        if getattr(self, "handle", None):
            for g in self._geoms:
                self._lib.rtcReleaseGeometry(g)
            self._lib.rtcReleaseScene(self.handle)
            self._geoms = []
            self.handle = None

    def __del__(self):
        self.close()

