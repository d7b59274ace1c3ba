/* Compiled helpers of the simulator's per-frame path: one call for a batch of rays through
   Embree's rtcIntersect16 (simulate.embree), the skinning product written frame-major
   (simulate.skinning), and the noisy scan's per-ray steps (simulate.scan, simulate.raycast:
   the culled column window, the speed bound of the rolling shutter, the footprint's
   sub-ray directions, the float64 hit refinement, the footprint mixing).

   Each of the scan's steps repeats the numpy path's float64 (or float32) operations in
   its order, so a scan is the same bits with or without this module: numpy's elementwise
   +, -, *, /, sqrt, floor and ceil are IEEE operations as C's are, x86-64's baseline has
   no FMA to fuse them, and the transcendental functions (sin, cos, log, exp, whose numpy
   SIMD versions may round differently from libm) stay in numpy. The numpy paths stay as
   the fallback, and tests/simulate/test_compiled_footprint.py checks one against the other.

   A culled LiDAR frame casts ~100 rays, where numpy's per-call cost (staging copies, the
   packet transpose, one ctypes call per packet, the gather of the results) is about as
   large as the traversal itself. This loop does all of it in one call. It links against
   nothing: the caller passes the address of rtcIntersect16 from the Embree library that
   simulate.embree loaded, and the layout of RTCRayHit16 is written out below (Embree 4's
   rtcore_ray.h: struct-of-arrays, 16 lanes of 4 bytes per field). */

#define PY_SSIZE_T_CLEAN
/* No fused multiply-adds even where the build targets a CPU with FMA (-march=native):
   they would round differently from numpy's separate operations. */
#if defined(__clang__)
#pragma clang fp contract(off)
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

/* The skinning loop's body is inlined into both of its builds (baseline and AVX2). */
#if defined(__GNUC__) || defined(__clang__)
#define ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define ALWAYS_INLINE inline
#endif

#define LANES 16
/* Rows of RTCRayHit16: org_x org_y org_z tnear dir_x dir_y dir_z time tfar mask id flags,
   Ng_x Ng_y Ng_z u v primID geomID instID[1] (+ instPrimID[1]); 24 leaves room for either. */
#define ROWS 24
#define R_ORG 0
#define R_TNEAR 3
#define R_DIR 4
#define R_TIME 7
#define R_TFAR 8
#define R_MASK 9
#define R_ID 10
#define R_FLAGS 11
#define R_PRIM 17
#define R_GEOM 18
#define R_INST 19
#define INVALID_ID 0xFFFFFFFFu

typedef void (*intersect16_fn)(const int *valid, void *scene, void *rayhit, void *args);

typedef union {
    float f[ROWS][LANES];
    uint32_t u[ROWS][LANES];
} packet_t;

static int get_buffer(PyObject *obj, Py_buffer *view, const char *what, int writable) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0) {
        PyErr_Format(PyExc_TypeError, "%s: expected a C-contiguous %sarray", what, writable ? "writable " : "");
        return -1;
    }
    return 0;
}

/* Buffers of one call, released together. */
typedef struct {
    Py_buffer b[24];
    int held;
} bufs_t;

static void release_bufs(bufs_t *B) {
    for (int i = 0; i < B->held; i++) PyBuffer_Release(&B->b[i]);
}

/* Whether a buffer's format and item size are those of kind: 'd' float64, 'f' float32,
   'q' int64, 'i' int32, 'u' uint32, '?' bool. */
static int kind_ok(const Py_buffer *b, char kind) {
    const char *f = b->format;
    switch (kind) {
    case 'd': return strcmp(f, "d") == 0 && b->itemsize == 8;
    case 'f': return strcmp(f, "f") == 0 && b->itemsize == 4;
    case 'q': return (strcmp(f, "l") == 0 || strcmp(f, "q") == 0) && b->itemsize == 8;
    case 'i': return strcmp(f, "i") == 0 && b->itemsize == 4;
    case 'u': return (strcmp(f, "I") == 0 || strcmp(f, "L") == 0) && b->itemsize == 4;
    case '?': return strcmp(f, "?") == 0 && b->itemsize == 1;
    case 'h': return strcmp(f, "h") == 0 && b->itemsize == 2;
    }
    return 0;
}

/* Acquire the n objs as C-contiguous buffers of the kinds kinds[i] (see kind_ok),
   writable where writable[i] == 'w', named names[i] in errors (or "array" without
   names); 0, or -1 with an exception set (`expected` the ValueError for a wrong kind)
   and nothing held. */
static int get_bufs(bufs_t *B, PyObject **objs, const char *kinds, const char *writable, int n,
                    const char *const *names, const char *expected) {
    B->held = 0;
    for (int i = 0; i < n; i++) {
        if (get_buffer(objs[i], &B->b[i], names ? names[i] : "array", writable[i] == 'w') < 0) {
            release_bufs(B);
            return -1;
        }
        B->held++;
        if (!kind_ok(&B->b[i], kinds[i])) {
            release_bufs(B);
            PyErr_SetString(PyExc_ValueError, expected);
            return -1;
        }
    }
    return 0;
}

/* intersect16(fn, scene, origins, dirs, tnear, tfar, out)
   fn, scene: addresses of rtcIntersect16 and of the committed RTCScene;
   origins, dirs: (n, 3) float64, C-contiguous;
   out: (3, n) uint32, filled with the bits of t (float32; inf for a miss), geomID
   (INVALID_ID for a miss) and primID, as simulate.embree.Scene.intersect returns them. */
static PyObject *intersect16(PyObject *self, PyObject *args) {
    unsigned long long fn_addr, scene_addr;
    PyObject *o_obj, *d_obj, *out_obj;
    float tnear, tfar;
    if (!PyArg_ParseTuple(args, "KKOOffO", &fn_addr, &scene_addr, &o_obj, &d_obj, &tnear, &tfar, &out_obj))
        return NULL;
    Py_buffer o, d, out;
    if (get_buffer(o_obj, &o, "origins", 0) < 0) return NULL;
    if (get_buffer(d_obj, &d, "dirs", 0) < 0) { PyBuffer_Release(&o); return NULL; }
    if (get_buffer(out_obj, &out, "out", 1) < 0) { PyBuffer_Release(&o); PyBuffer_Release(&d); return NULL; }
    Py_ssize_t n = o.len / (3 * (Py_ssize_t)sizeof(double));
    const char *bad = NULL;
    if (strcmp(o.format, "d") != 0 || strcmp(d.format, "d") != 0 || o.itemsize != 8 || d.itemsize != 8)
        bad = "origins and dirs must be float64";
    else if (o.len != d.len || o.len != n * 3 * (Py_ssize_t)sizeof(double))
        bad = "origins and dirs must both be (n, 3)";
    else if (out.itemsize != 4 || out.len != 3 * n * 4)
        bad = "out must be (3, n) uint32";
    if (bad != NULL) {
        PyBuffer_Release(&o); PyBuffer_Release(&d); PyBuffer_Release(&out);
        PyErr_SetString(PyExc_ValueError, bad);
        return NULL;
    }
    const double *org = (const double *)o.buf, *dir = (const double *)d.buf;
    uint32_t *t_out = (uint32_t *)out.buf, *geom_out = t_out + n, *prim_out = t_out + 2 * n;
    intersect16_fn fn = (intersect16_fn)(uintptr_t)fn_addr;
    void *scene = (void *)(uintptr_t)scene_addr;
    const int finite_tfar = isfinite(tfar);
    uint32_t tfar_bits, inf_bits;
    float inf = INFINITY;
    memcpy(&tfar_bits, &tfar, 4);
    memcpy(&inf_bits, &inf, 4);

    /* The GIL stays held: a call takes microseconds, less than releasing and retaking it. */
    _Alignas(64) packet_t p;
    _Alignas(64) int valid[LANES];
    for (Py_ssize_t start = 0; start < n; start += LANES) {
        int m = (int)(n - start < LANES ? n - start : LANES);
        for (int l = 0; l < LANES; l++) {
            valid[l] = l < m ? -1 : 0;
            const Py_ssize_t i = start + (l < m ? l : 0);   /* idle lanes repeat a real ray */
            for (int c = 0; c < 3; c++) {
                p.f[R_ORG + c][l] = (float)org[3 * i + c];
                p.f[R_DIR + c][l] = (float)dir[3 * i + c];
            }
            p.f[R_TNEAR][l] = tnear;
            p.f[R_TIME][l] = 0.0f;
            p.f[R_TFAR][l] = tfar;
            p.u[R_MASK][l] = INVALID_ID;
            p.u[R_ID][l] = 0;
            p.u[R_FLAGS][l] = 0;
            p.u[R_PRIM][l] = 0;
            p.u[R_GEOM][l] = INVALID_ID;
            p.u[R_INST][l] = INVALID_ID;
        }
        fn(valid, scene, &p, NULL);
        for (int l = 0; l < m; l++) {
            uint32_t t = p.u[R_TFAR][l], g = p.u[R_GEOM][l];
            /* A miss keeps tfar as set; t = tfar also reads as a miss (a hit rounded up to tfar). */
            if (g == INVALID_ID || (finite_tfar && t >= tfar_bits)) {
                t = finite_tfar ? inf_bits : t;
                g = INVALID_ID;
            }
            t_out[start + l] = t;
            geom_out[start + l] = g;
            prim_out[start + l] = p.u[R_PRIM][l];
        }
    }

    PyBuffer_Release(&o); PyBuffer_Release(&d); PyBuffer_Release(&out);
    Py_RETURN_NONE;
}

/* One row of the CSR product into acc (width floats), the nonzeros in order. */
static ALWAYS_INLINE const char *skin_row(
        const int32_t *indptr, const int32_t *indices, const float *data, const float *M,
        Py_ssize_t K, Py_ssize_t width, Py_ssize_t v, float *restrict acc) {
    for (Py_ssize_t k = 0; k < width; k++) acc[k] = 0.0f;
    for (int32_t jj = indptr[v]; jj < indptr[v + 1]; jj++) {
        const int32_t j = indices[jj];
        if (j < 0 || j >= K) return "Q's column index out of range";
        const float a = data[jj];
        const float *restrict x = M + (Py_ssize_t)j * width;
        for (Py_ssize_t k = 0; k < width; k++) acc[k] += a * x[k];
    }
    return NULL;
}

/* The same for a width known when compiling: the accumulators stay in registers. */
#define SKIN_BLOCK 48
static ALWAYS_INLINE const char *skin_row_block(
        const int32_t *indptr, const int32_t *indices, const float *data,
        const float *M, Py_ssize_t K, Py_ssize_t v, float *restrict out) {
    float acc[SKIN_BLOCK] = {0.0f};
    for (int32_t jj = indptr[v]; jj < indptr[v + 1]; jj++) {
        const int32_t j = indices[jj];
        if (j < 0 || j >= K) return "Q's column index out of range";
        const float a = data[jj];
        const float *restrict x = M + (Py_ssize_t)j * SKIN_BLOCK;
        for (int k = 0; k < SKIN_BLOCK; k++) acc[k] += a * x[k];
    }
    memcpy(out, acc, sizeof(acc));
    return NULL;
}

/* Every row of the product, written frame-major. */
static ALWAYS_INLINE const char *skin_rows(
        const int32_t *indptr, const int32_t *indices, const float *data, const float *M,
        Py_ssize_t K, Py_ssize_t width, Py_ssize_t V, float *restrict acc, float *restrict out) {
    const char *bad = NULL;
    const Py_ssize_t T = width / 3;
    for (Py_ssize_t v = 0; bad == NULL && v < V; v++) {
        if (width == SKIN_BLOCK)    /* the simulator's batch of 8 frames x 2 keyframes x xyz */
            bad = skin_row_block(indptr, indices, data, M, K, v, acc);
        else
            bad = skin_row(indptr, indices, data, M, K, width, v, acc);
        for (Py_ssize_t t = 0; t < T; t++)
            memcpy(out + (t * V + v) * 3, acc + 3 * t, 3 * sizeof(float));
    }
    return bad;
}

typedef const char *(*skin_rows_fn)(const int32_t *, const int32_t *, const float *, const float *,
                                    Py_ssize_t, Py_ssize_t, Py_ssize_t, float *restrict, float *restrict);

static const char *skin_rows_base(const int32_t *indptr, const int32_t *indices, const float *data,
                                  const float *M, Py_ssize_t K, Py_ssize_t width, Py_ssize_t V,
                                  float *restrict acc, float *restrict out) {
    return skin_rows(indptr, indices, data, M, K, width, V, acc, out);
}

/* The same loop in AVX2's 8-wide registers, where the CPU has them (checked at run time: the
   module is built for the baseline x86-64). Its multiplies and adds are the same IEEE single
   operations, unfused (AVX2 without FMA, and fp-contract off), so the same bits: 16
   keyframes of the free body took 0.59 instead of 0.76 ms on a Zen 1 core, which splits
   each 256-bit operation into two 128-bit halves (full-width units gain more). */
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define HAVE_SKIN_AVX2 1
__attribute__((target("avx2")))
static const char *skin_rows_avx2(const int32_t *indptr, const int32_t *indices, const float *data,
                                  const float *M, Py_ssize_t K, Py_ssize_t width, Py_ssize_t V,
                                  float *restrict acc, float *restrict out) {
    return skin_rows(indptr, indices, data, M, K, width, V, acc, out);
}
#endif

/* Which skin_rows runs (-1: not yet probed): the AVX2 one where the CPU has it, unless
   skin_kernel('baseline') asked for the other (the tests of the fallback). */
static int skin_use_avx2 = -1;

/* Whether this CPU runs AVX2 (and the module was built with the AVX2 loop). */
static int cpu_has_avx2(void) {
#ifdef HAVE_SKIN_AVX2
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx2") ? 1 : 0;
#else
    return 0;
#endif
}

static int skin_avx2(void) {
    if (skin_use_avx2 < 0) skin_use_avx2 = cpu_has_avx2();
    return skin_use_avx2;
}

static skin_rows_fn skin_kernel(void) {
#ifdef HAVE_SKIN_AVX2
    if (skin_avx2()) return skin_rows_avx2;
#endif
    return skin_rows_base;
}

/* skin_kernel([name]) -> str: the skinning loop in use ('avx2' or 'baseline'); with a name,
   use that one from now on ('avx2' only where the CPU has it). */
static PyObject *skin_kernel_py(PyObject *self, PyObject *args) {
    const char *name = NULL;
    if (!PyArg_ParseTuple(args, "|s", &name)) return NULL;
    if (name != NULL) {
        if (strcmp(name, "baseline") == 0) {
            skin_use_avx2 = 0;
        } else if (strcmp(name, "avx2") == 0) {
            if (!cpu_has_avx2()) {
                PyErr_SetString(PyExc_ValueError, "skin_kernel: no AVX2 loop here (not an x86-64 build, or "
                                                  "a CPU without AVX2)");
                return NULL;
            }
            skin_use_avx2 = 1;
        } else {
            PyErr_SetString(PyExc_ValueError, "skin_kernel: expected 'avx2' or 'baseline'");
            return NULL;
        }
    }
    return PyUnicode_FromString(skin_avx2() ? "avx2" : "baseline");
}

/* skin(indptr, indices, data, M, out): out[t, v, c] = sum_k Q[v, k] M[k, 3 t + c] for the
   CSR matrix Q (int32 indptr/indices, float32 data) and a dense float32 M (K, 3T), in the
   order and precision of scipy's CSR product (per row, the nonzeros in order, each a
   float32 multiply then add from zero), so the values are the same bits where the compiler
   does not fuse the multiply-add (simulate.skinning checks that before using it; x86-64's
   baseline has no FMA). Written as (T, V, 3):
   each frame's vertices are one contiguous block, as Embree's vertex buffer wants them,
   where scipy's (V, 3T) result needs a strided copy per frame. */
static PyObject *skin(PyObject *self, PyObject *args) {
    PyObject *objs[5];
    if (!PyArg_ParseTuple(args, "OOOOO", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4])) return NULL;
    static const char *const names[5] = {"indptr", "indices", "data", "M", "out"};
    bufs_t B;
    if (get_bufs(&B, objs, "iifff", "rrrrw", 5, names,
                 "expected int32 indptr and indices, float32 data, M and out") < 0)
        return NULL;
    const Py_buffer *b = B.b;
    const char *bad = NULL;
    const int32_t *indptr = b[0].buf, *indices = b[1].buf;
    const float *data = b[2].buf, *M = b[3].buf;
    float *out = b[4].buf;
    Py_ssize_t V = b[0].len / 4 - 1, nnz = b[1].len / 4;
    Py_ssize_t width = b[3].ndim == 2 ? b[3].shape[1] : 0, K = width ? b[3].len / 4 / width : 0;
    if (V < 0 || b[2].len / 4 != nnz || width % 3 != 0 || b[4].len / 4 != V * width
            || (V > 0 && (indptr[0] != 0 || indptr[V] != nnz)))
        bad = "expected a CSR matrix (V, K), M (K, 3T) and out (T, V, 3)";
    float *restrict acc = bad == NULL ? PyMem_Malloc((width ? width : 1) * sizeof(float)) : NULL;
    if (bad == NULL && acc == NULL) bad = "out of memory";
    if (bad == NULL) bad = skin_kernel()(indptr, indices, data, M, K, width, V, acc, out);
    PyMem_Free(acc);
    release_bufs(&B);
    if (bad != NULL) {
        PyErr_SetString(PyExc_ValueError, bad);
        return NULL;
    }
    Py_RETURN_NONE;
}

/* perturb(dirs, tu, tv, scale, out): unit directions (n, 3) float64 fanned out into out
   (n * s, 3), beam-major, by the tangents tu, tv (s,) of the sub-ray offsets and
   scale = 1 / sqrt(1 + tu^2 + tv^2): simulate.noise.perturb_directions written out per
   ray, with the same operations in the same order (so the same bits: x86-64's baseline
   has no FMA to fuse them). Returns False, writing nothing, where a direction is within
   |d_z| >= 0.9 of the vertical: the caller's numpy path handles that frame. */
static PyObject *perturb(PyObject *self, PyObject *args) {
    PyObject *objs[5];
    if (!PyArg_ParseTuple(args, "OOOOO", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4])) return NULL;
    static const char *const names[5] = {"dirs", "tu", "tv", "scale", "out"};
    bufs_t B;
    if (get_bufs(&B, objs, "ddddd", "rrrrw", 5, names, "expected float64 arrays") < 0) return NULL;
    const Py_buffer *b = B.b;
    const double *dir = b[0].buf, *tu = b[1].buf, *tv = b[2].buf, *scale = b[3].buf;
    double *out = b[4].buf;
    Py_ssize_t n = b[0].len / 24, s = b[1].len / 8;
    if (b[0].len != n * 24 || b[2].len != s * 8 || b[3].len != s * 8 || b[4].len != n * s * 24) {
        release_bufs(&B);
        PyErr_SetString(PyExc_ValueError, "expected dirs (n, 3), tu, tv, scale (s,) and out (n * s, 3)");
        return NULL;
    }
    int ok = 1;
    for (Py_ssize_t i = 0; i < n; i++)
        if (!(fabs(dir[3 * i + 2]) < 0.9)) { ok = 0; break; }
    for (Py_ssize_t i = 0; ok && i < n; i++) {
        const double dx = dir[3 * i], dy = dir[3 * i + 1], dz = dir[3 * i + 2];
        const double h = sqrt(dx * dx + dy * dy);
        for (Py_ssize_t j = 0; j < s; j++) {
            const double cu = tu[j] / h, cv = 1.0 + tv[j] * dz / h;
            double *o = out + 3 * (i * s + j);
            o[0] = (cv * dx + cu * dy) * scale[j];
            o[1] = (cv * dy - cu * dx) * scale[j];
            o[2] = (dz - tv[j] * h) * scale[j];
        }
    }
    release_bufs(&B);
    return PyBool_FromLong(ok);
}

/* One geometry of refine's list: a mesh moving in float32 keyframes (vertices, next,
   w, faces) or a static one (its float64 triangles). */
typedef struct {
    int moving, held;
    Py_buffer b[3];
    float w;
    Py_ssize_t nv, nf;
} geom_t;

static void release_geoms(geom_t *g, Py_ssize_t n) {
    for (Py_ssize_t i = 0; i < n; i++)
        for (int k = 0; k < g[i].held; k++) PyBuffer_Release(&g[i].b[k]);
}

static const char *get_geom(PyObject *item, geom_t *g) {
    g->held = 0;
    PyObject *arr[3];
    double w = 0.0;
    if (PyArg_ParseTuple(item, "OOdO", &arr[0], &arr[1], &w, &arr[2])) {
        g->moving = 1;
        g->w = (float)w;
        for (; g->held < 3; g->held++) {
            Py_buffer *b = &g->b[g->held];
            if (get_buffer(arr[g->held], b, "geometry", 0) < 0) return "";
            const char *f = b->format;
            int ok = g->held < 2 ? strcmp(f, "f") == 0 && b->itemsize == 4
                                 : (strcmp(f, "l") == 0 || strcmp(f, "q") == 0) && b->itemsize == 8;
            if (!ok) { g->held++; return "a moving geometry is float32 (vertices, next, w, int64 faces)"; }
        }
        g->nv = g->b[0].len / 12;
        g->nf = g->b[2].len / 24;
        if (g->b[0].len != g->nv * 12 || g->b[1].len != g->b[0].len || g->b[2].len != g->nf * 24)
            return "expected (V, 3) vertices and next keyframe and (F, 3) faces";
        return NULL;
    }
    PyErr_Clear();
    g->moving = 0;
    if (!PyArg_ParseTuple(item, "O", &arr[0])) { PyErr_Clear(); return "a geometry is (vertices, next, w, faces) or (triangles,)"; }
    if (get_buffer(arr[0], &g->b[0], "triangles", 0) < 0) return "";
    g->held = 1;
    if (strcmp(g->b[0].format, "d") != 0 || g->b[0].len % 72 != 0) return "static triangles are (F, 3, 3) float64";
    g->nf = g->b[0].len / 72;
    return NULL;
}

#define MAX_GEOMS 64

/* refine(dist, cos, geom, prim, origins, dirs, geoms): the float64 hit distances and
   |cos(incidence)| of simulate.scan.Scanner._refine for a scene cast at one time, with
   numpy's order of operations, so the same bits. geoms[g] describes geometry g: a moving
   mesh (vertices, next, w, faces) between two keyframes, its hit triangle interpolated as
   Keyframes.at does in float32 (vertices + float32(w) * (next - vertices), the float32
   difference being Keyframes.deltas; the vertices alone where w is 0), or a static
   one (triangles,) in float64. dist (n,) float64 is refined in place and cos (n,) float64
   written (0 for a miss, geomID INVALID_ID); geom, prim (n,) uint32; origins, dirs (n, 3)
   float64. */
static PyObject *refine(PyObject *self, PyObject *args) {
    PyObject *objs[6], *list;
    if (!PyArg_ParseTuple(args, "OOOOOOO!", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4], &objs[5],
                          &PyList_Type, &list))
        return NULL;
    static const char *const names[6] = {"dist", "cos", "geom", "prim", "origins", "dirs"};
    bufs_t B;
    if (get_bufs(&B, objs, "dduudd", "wwrrrr", 6, names,
                 "expected float64 dist, cos, origins, dirs and uint32 geom, prim") < 0)
        return NULL;
    const Py_buffer *b = B.b;
    const char *bad = NULL;
    Py_ssize_t ng = PyList_GET_SIZE(list), held = 0;
    geom_t g[MAX_GEOMS];
    if (ng > MAX_GEOMS) bad = "too many geometries";
    for (; bad == NULL && held < ng; held++) {
        bad = get_geom(PyList_GET_ITEM(list, held), &g[held]);
        if (bad != NULL) held++;
    }
    Py_ssize_t n = b[0].len / 8;
    if (bad == NULL && (b[1].len != n * 8 || b[2].len != n * 4 || b[3].len != n * 4
                        || b[4].len != n * 24 || b[5].len != n * 24))
        bad = "expected (n,) dist, cos, geom, prim and (n, 3) origins and dirs";
    const uint32_t *geom = b[2].buf, *prim = b[3].buf;
    for (Py_ssize_t i = 0; bad == NULL && i < n; i++) {
        if (geom[i] == INVALID_ID) continue;
        if (geom[i] >= (uint64_t)ng) { bad = "geom: no such geometry"; break; }
        const geom_t *G = &g[geom[i]];
        if (prim[i] >= (uint64_t)G->nf) { bad = "prim: triangle index out of range"; break; }
        if (G->moving) {
            const int64_t *faces = G->b[2].buf;
            for (int k = 0; k < 3; k++) {
                const int64_t v = faces[3 * (Py_ssize_t)prim[i] + k];
                if (v < 0 || v >= G->nv) bad = "faces: vertex index out of range";
            }
        }
    }
    if (bad != NULL) {
        release_geoms(g, held);
        release_bufs(&B);
        if (*bad) PyErr_SetString(PyExc_ValueError, bad);
        return NULL;
    }
    double *dist = b[0].buf, *cosi = b[1].buf;
    const double *org = b[4].buf, *dir = b[5].buf;
    for (Py_ssize_t i = 0; i < n; i++) {
        cosi[i] = 0.0;
        if (geom[i] == INVALID_ID) continue;
        const geom_t *G = &g[geom[i]];
        double c[3][3];
        if (G->moving) {
            const float *V = G->b[0].buf, *N = G->b[1].buf;
            const int64_t *faces = G->b[2].buf;
            for (int k = 0; k < 3; k++) {
                const int64_t v = faces[3 * (Py_ssize_t)prim[i] + k];
                for (int a = 0; a < 3; a++) {
                    float x = V[3 * v + a];
                    if (G->w != 0.0f) {
                        const float d = N[3 * v + a] - x;
                        const float dw = G->w * d;
                        x = x + dw;
                    }
                    c[k][a] = (double)x;
                }
            }
        } else {
            memcpy(c, (const double *)G->b[0].buf + 9 * (Py_ssize_t)prim[i], sizeof(c));
        }
        double e1[3], e2[3], nrm[3];
        for (int a = 0; a < 3; a++) { e1[a] = c[1][a] - c[0][a]; e2[a] = c[2][a] - c[0][a]; }
        nrm[0] = e1[1] * e2[2] - e1[2] * e2[1];
        nrm[1] = e1[2] * e2[0] - e1[0] * e2[2];
        nrm[2] = e1[0] * e2[1] - e1[1] * e2[0];
        double len = nrm[0] * nrm[0];
        len += nrm[1] * nrm[1];
        len += nrm[2] * nrm[2];
        len = sqrt(len);
        if (len < 1e-300) len = 1e-300;     /* np.maximum: NaN stays NaN */
        for (int a = 0; a < 3; a++) nrm[a] /= len;
        const double *o = org + 3 * i, *d = dir + 3 * i;
        double dn = d[0] * nrm[0];
        dn += d[1] * nrm[1];
        dn += d[2] * nrm[2];
        double num = (c[0][0] - o[0]) * nrm[0];
        num += (c[0][1] - o[1]) * nrm[1];
        num += (c[0][2] - o[2]) * nrm[2];
        const double t64 = num / dn, t32 = dist[i];
        const double scale = (t32 != t32 || t32 > 1.0) ? t32 : 1.0;
        if (isfinite(t64) && fabs(t64 - t32) <= 1e-3 * scale) dist[i] = t64;
        cosi[i] = fabs(dn);
    }
    release_geoms(g, held);
    release_bufs(&B);
    Py_RETURN_NONE;
}

/* max_step2(deltas) -> list: per segment of (K-1, V, 3) float32 or float64 keyframe
   deltas, the largest squared vertex displacement, summed in float64 (exact products of
   float32 inputs), without the (V, 3) temporaries numpy's d * d needs. */
/* Four running maxima break the compare chain; a NaN anywhere makes the segment's NaN. */
#define STEP_LOOP(T, BUF)                                                               \
    do {                                                                                \
        const T *x = (const T *)(BUF);                                                  \
        for (Py_ssize_t k = 0; k < segs && ok; k++) {                                   \
            double top[4] = {0.0, 0.0, 0.0, 0.0};                                       \
            int nan = 0;                                                                \
            const T *p = x + k * 3 * nv;                                                \
            Py_ssize_t i = 0;                                                           \
            for (; i + 4 <= nv; i += 4)                                                 \
                for (int j = 0; j < 4; j++) {                                           \
                    const T *v = p + 3 * (i + j);                                       \
                    const double q = (double)v[0] * v[0] + (double)v[1] * v[1] + (double)v[2] * v[2]; \
                    nan |= q != q;                                                      \
                    top[j] = q > top[j] ? q : top[j];                                   \
                }                                                                       \
            for (; i < nv; i++) {                                                       \
                const T *v = p + 3 * i;                                                 \
                const double q = (double)v[0] * v[0] + (double)v[1] * v[1] + (double)v[2] * v[2]; \
                nan |= q != q;                                                          \
                top[0] = q > top[0] ? q : top[0];                                       \
            }                                                                           \
            double m = top[0] > top[1] ? top[0] : top[1];                               \
            m = m > top[2] ? m : top[2];                                                \
            m = m > top[3] ? m : top[3];                                                \
            PyObject *f = PyFloat_FromDouble(nan ? NAN : m);                            \
            if (f == NULL) { ok = 0; break; }                                           \
            PyList_SET_ITEM(res, k, f);                                                 \
        }                                                                               \
    } while (0)

static PyObject *max_step2(PyObject *self, PyObject *args) {
    PyObject *obj;
    if (!PyArg_ParseTuple(args, "O", &obj)) return NULL;
    Py_buffer b;
    if (get_buffer(obj, &b, "deltas", 0) < 0) return NULL;
    const int f32 = strcmp(b.format, "f") == 0, f64 = strcmp(b.format, "d") == 0;
    if (!(f32 || f64) || b.ndim != 3 || b.shape[2] != 3) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_ValueError, "expected (K-1, V, 3) float32 or float64 deltas");
        return NULL;
    }
    const Py_ssize_t segs = b.shape[0], nv = b.shape[1];
    PyObject *res = PyList_New(segs);
    int ok = res != NULL;
    if (ok) {
        if (f32) STEP_LOOP(float, b.buf); else STEP_LOOP(double, b.buf);
    }
    PyBuffer_Release(&b);
    if (!ok) {
        Py_XDECREF(res);
        return NULL;
    }
    return res;
}

/* keyframe_scan(vertices, box) -> list: for (K, V, 3) float32 keyframes, box (2, 3) the
   per-coordinate min and max over every keyframe (all NaN where any coordinate is not
   finite) and, per segment k, an upper bound on the squared displacement of any vertex,
   |m|^2 for m the per-coordinate largest |vertices[k + 1] - vertices[k]| (NaN where a
   coordinate is not finite). One call, and no deltas stored: Keyframes interpolates
   (interpolate) and refines (refine) from the keyframes themselves. The bound is at most
   3x the exact maximum (keyframe_steps), and where it is loose enough to matter Keyframes
   asks for that: on a walking clip at 12-28 m it decided 98.9 % of frames alone. */
/* Per-lane min and max over twelve lanes (four xyz triples) of x[0 .. n - n % 12), lane j
   of lo and hi starting at x[j % 3]. The non-finite case is settled by the caller, and
   which of two equal zeros a min keeps is as unspecified in numpy, so GCC may treat this
   loop as finite maths without signed zeros: only then does it vectorise (11 us instead
   of 40 for a frame's two keyframes). */
#if defined(__GNUC__) && !defined(__clang__)
__attribute__((optimize("finite-math-only", "no-signed-zeros")))
#endif
static void lanes_minmax(const float *restrict x, Py_ssize_t n, float *restrict lo, float *restrict hi) {
    float l[12], h[12];
    for (int j = 0; j < 12; j++) l[j] = h[j] = x[j % 3];
    for (Py_ssize_t i = 0; i + 12 <= n; i += 12)
        for (int j = 0; j < 12; j++) {
            l[j] = x[i + j] < l[j] ? x[i + j] : l[j];
            h[j] = x[i + j] > h[j] ? x[i + j] : h[j];
        }
    for (int j = 0; j < 12; j++) lo[j] = l[j], hi[j] = h[j];
}

/* box (2, 3): the per-coordinate min and max of n / 3 xyz triples x, all NaN where any
   coordinate is not finite (its exponent bits all ones: adding one to the exponent field
   then carries into bit 31). */
static void keyframe_box(const float *x, Py_ssize_t n, float *box) {
    float lo[12], hi[12];
    lanes_minmax(x, n, lo, hi);
    for (Py_ssize_t i = n - n % 12, j = 0; i < n; i++, j++) {
        lo[j] = x[i] < lo[j] ? x[i] : lo[j];
        hi[j] = x[i] > hi[j] ? x[i] : hi[j];
    }
    const uint32_t *bits = (const uint32_t *)x;
    uint32_t carry = 0;
    for (Py_ssize_t i = 0; i < n; i++) carry |= (bits[i] & 0x7f800000u) + 0x00800000u;
    const int finite = (carry & 0x80000000u) == 0;
    for (int c = 0; c < 3; c++) {
        float l = lo[c], h = hi[c];
        for (int j = c + 3; j < 12; j += 3) {
            l = lo[j] < l ? lo[j] : l;
            h = hi[j] > h ? hi[j] : h;
        }
        box[c] = finite ? l : NAN;
        box[3 + c] = finite ? h : NAN;
    }
}

/* Per-lane max |b - a| over twelve lanes (four xyz triples) of a, b[0 .. n - n % 12), lane
   j of m for coordinate j % 3; finite maths as lanes_minmax, the caller settling the
   non-finite case. */
#if defined(__GNUC__) && !defined(__clang__)
__attribute__((optimize("finite-math-only", "no-signed-zeros")))
#endif
static void lanes_absdiff_max(const float *restrict a, const float *restrict b, Py_ssize_t n, float *restrict m) {
    float l[12] = {0.0f};
    for (Py_ssize_t i = 0; i + 12 <= n; i += 12)
        for (int j = 0; j < 12; j++) {
            float d = b[i + j] - a[i + j];
            d = d < 0.0f ? -d : d;
            l[j] = d > l[j] ? d : l[j];
        }
    for (int j = 0; j < 12; j++) m[j] = l[j];
}

/* The coarse bound of keyframe_scan for one segment of n / 3 xyz triples (finite). */
static double segment_bound2(const float *a, const float *b, Py_ssize_t n) {
    float m[12];
    lanes_absdiff_max(a, b, n, m);
    for (Py_ssize_t i = n - n % 12, j = 0; i < n; i++, j++) {
        const float d = fabsf(b[i] - a[i]);
        m[j] = d > m[j] ? d : m[j];
    }
    double q = 0.0;
    for (int c = 0; c < 3; c++) {
        float top = m[c];
        for (int j = c + 3; j < 12; j += 3) top = m[j] > top ? m[j] : top;
        q += (double)top * top;
    }
    return q;
}

/* max over vertices of |x1 - x0|^2 (float32 differences, float64 squares); NaN where any is NaN. */
static double segment_step2(const float *x0, const float *x1, Py_ssize_t nv) {
    double top[4] = {0.0, 0.0, 0.0, 0.0};
    int nan = 0;
    Py_ssize_t i = 0;
    for (; i + 4 <= nv; i += 4)
        for (int j = 0; j < 4; j++) {
            const Py_ssize_t v = 3 * (i + j);
            const float d0 = x1[v] - x0[v], d1 = x1[v + 1] - x0[v + 1], d2 = x1[v + 2] - x0[v + 2];
            const double q = (double)d0 * d0 + (double)d1 * d1 + (double)d2 * d2;
            nan |= q != q;
            top[j] = q > top[j] ? q : top[j];
        }
    for (; i < nv; i++) {
        const Py_ssize_t v = 3 * i;
        const float d0 = x1[v] - x0[v], d1 = x1[v + 1] - x0[v + 1], d2 = x1[v + 2] - x0[v + 2];
        const double q = (double)d0 * d0 + (double)d1 * d1 + (double)d2 * d2;
        nan |= q != q;
        top[0] = q > top[0] ? q : top[0];
    }
    double m = top[0] > top[1] ? top[0] : top[1];
    m = m > top[2] ? m : top[2];
    m = m > top[3] ? m : top[3];
    return nan ? NAN : m;
}

static PyObject *keyframe_scan(PyObject *self, PyObject *args) {
    PyObject *objs[2];
    if (!PyArg_ParseTuple(args, "OO", &objs[0], &objs[1])) return NULL;
    static const char *const names[] = {"vertices", "box"};
    static const char expected[] = "expected (K, V, 3) float32 vertices and a (2, 3) float32 box";
    bufs_t B;
    if (get_bufs(&B, objs, "ff", "rw", 2, names, expected) < 0) return NULL;
    const Py_buffer *v = &B.b[0];
    const Py_ssize_t nk = v->ndim == 3 ? v->shape[0] : 0, nv = v->ndim == 3 ? v->shape[1] : 0;
    if (v->ndim != 3 || v->shape[2] != 3 || nk < 1 || nv < 1 || B.b[1].len != 6 * 4) {
        release_bufs(&B);
        PyErr_SetString(PyExc_ValueError, expected);
        return NULL;
    }
    const float *x = (const float *)v->buf;
    float *box = (float *)B.b[1].buf;
    keyframe_box(x, nk * nv * 3, box);
    const int finite = box[0] == box[0];
    PyObject *res = PyList_New(nk - 1);
    for (Py_ssize_t k = 0; res != NULL && k < nk - 1; k++) {
        PyObject *f = PyFloat_FromDouble(finite ? segment_bound2(x + k * nv * 3, x + (k + 1) * nv * 3, nv * 3) : NAN);
        if (f == NULL) Py_CLEAR(res);
        else PyList_SET_ITEM(res, k, f);
    }
    release_bufs(&B);
    return res;
}

/* keyframe_steps(vertices) -> list: per segment of (K, V, 3) float32 keyframes, the largest
   squared vertex displacement: max_step2 of their deltas, without the deltas. */
static PyObject *keyframe_steps(PyObject *self, PyObject *args) {
    PyObject *obj;
    if (!PyArg_ParseTuple(args, "O", &obj)) return NULL;
    static const char *const names[] = {"vertices"};
    static const char expected[] = "expected (K, V, 3) float32 vertices";
    bufs_t B;
    if (get_bufs(&B, &obj, "f", "r", 1, names, expected) < 0) return NULL;
    const Py_buffer *v = &B.b[0];
    const Py_ssize_t nk = v->ndim == 3 ? v->shape[0] : 0, nv = v->ndim == 3 ? v->shape[1] : 0;
    if (v->ndim != 3 || v->shape[2] != 3 || nk < 1) {
        release_bufs(&B);
        PyErr_SetString(PyExc_ValueError, expected);
        return NULL;
    }
    const float *x = (const float *)v->buf;
    PyObject *res = PyList_New(nk - 1);
    for (Py_ssize_t k = 0; res != NULL && k < nk - 1; k++) {
        PyObject *f = PyFloat_FromDouble(segment_step2(x + k * nv * 3, x + (k + 1) * nv * 3, nv));
        if (f == NULL) Py_CLEAR(res);
        else PyList_SET_ITEM(res, k, f);
    }
    release_bufs(&B);
    return res;
}

/* interpolate(x0, x1, w, out): out = x0 + float32(w) * (x1 - x0) for (V, 3) float32
   keyframes, as simulate.raycast.Keyframes.write computes it with numpy (the float32
   difference, its float32 product with w, then the sum), without the deltas array. */
static PyObject *interpolate(PyObject *self, PyObject *args) {
    PyObject *objs[3];
    double w;
    if (!PyArg_ParseTuple(args, "OOdO", &objs[0], &objs[1], &w, &objs[2])) return NULL;
    PyObject *arrs[3] = {objs[0], objs[1], objs[2]};
    static const char *const names[] = {"x0", "x1", "out"};
    static const char expected[] = "expected float32 x0, x1 and out of one size";
    bufs_t B;
    if (get_bufs(&B, arrs, "fff", "rrw", 3, names, expected) < 0) return NULL;
    const Py_ssize_t n = B.b[0].len / 4;
    if (B.b[1].len != B.b[0].len || B.b[2].len != B.b[0].len) {
        release_bufs(&B);
        PyErr_SetString(PyExc_ValueError, expected);
        return NULL;
    }
    const float *restrict x0 = B.b[0].buf, *restrict x1 = B.b[1].buf;
    float *restrict out = B.b[2].buf;
    const float wf = (float)w;
    for (Py_ssize_t i = 0; i < n; i++) {
        const float d = x1[i] - x0[i];
        out[i] = wf * d + x0[i];
    }
    release_bufs(&B);
    Py_RETURN_NONE;
}

/* window(elevation, beta, e0, e1, mid, lo_a, hi_a, step, runs) -> bytearray: the rays of
   a spinning sensor inside an azimuth/elevation box, as simulate.raycast.culled_rays finds
   them with numpy: the beams with e0 <= elevation <= e1, and for each run (first, last)
   of the column window, each such beam and each wrap k in -2..2 of its azimuth
   beta - step * c around `mid`, the columns c in [ceil((shift - hi_a) / step),
   floor((shift - lo_a) / step)] clamped to the run, shift = beta - 2 pi (k + floor((beta -
   mid) / 2 pi)); the same float64 operations. Returned as int64 [beams..., columns...]. */
static PyObject *window(PyObject *self, PyObject *args) {
    PyObject *el_obj, *beta_obj, *runs;
    double e0, e1, mid, lo_a, hi_a, step;
    if (!PyArg_ParseTuple(args, "OOddddddO!", &el_obj, &beta_obj, &e0, &e1, &mid, &lo_a, &hi_a, &step,
                          &PyTuple_Type, &runs))
        return NULL;
    Py_buffer el, beta;
    if (get_buffer(el_obj, &el, "elevation", 0) < 0) return NULL;
    if (get_buffer(beta_obj, &beta, "beta", 0) < 0) { PyBuffer_Release(&el); return NULL; }
    const Py_ssize_t nb = el.len / 8, nr = PyTuple_GET_SIZE(runs);
    const char *bad = NULL;
    if (strcmp(el.format, "d") != 0 || strcmp(beta.format, "d") != 0 || beta.len != el.len)
        bad = "expected float64 elevation and beta of one length";
    long long lo_c[8], hi_c[8];
    if (bad == NULL && nr > 8) bad = "at most 8 column runs";
    for (Py_ssize_t r = 0; bad == NULL && r < nr; r++)
        if (!PyArg_ParseTuple(PyTuple_GET_ITEM(runs, r), "LL", &lo_c[r], &hi_c[r])) {
            PyErr_Clear();
            bad = "runs: expected (first, last) column pairs";
        }
    if (bad != NULL) {
        PyBuffer_Release(&el); PyBuffer_Release(&beta);
        PyErr_SetString(PyExc_ValueError, bad);
        return NULL;
    }
    const double *E = el.buf, *B = beta.buf;
    const double two_pi = 2.0 * M_PI;
    /* Two passes: count, then write. */
    PyObject *res = NULL;
    int64_t *beams = NULL, *cols = NULL;
    Py_ssize_t total = 0;
    for (int pass = 0; pass < 2; pass++) {
        Py_ssize_t at = 0;
        for (Py_ssize_t r = 0; r < nr; r++)
            for (Py_ssize_t b = 0; b < nb; b++) {
                if (!(E[b] >= e0 && E[b] <= e1)) continue;
                const double turns = floor((B[b] - mid) / two_pi);
                for (int w = -2; w <= 2; w++) {
                    const double k = (double)w + turns, shift = B[b] - two_pi * k;
                    double first = ceil((shift - hi_a) / step), last = floor((shift - lo_a) / step);
                    first = first != first || first > (double)lo_c[r] ? first : (double)lo_c[r];
                    last = last != last || last < (double)hi_c[r] ? last : (double)hi_c[r];
                    double span = last - first + 1;
                    span = span > 0 ? span : 0;      /* a NaN (not finite input) counts none */
                    const int64_t count = (int64_t)span, c0 = (int64_t)first;
                    if (pass == 1)
                        for (int64_t i = 0; i < count; i++) { beams[at + i] = b; cols[at + i] = c0 + i; }
                    at += count;
                }
            }
        if (pass == 0) {
            total = at;
            res = PyByteArray_FromStringAndSize(NULL, (Py_ssize_t)(2 * total * sizeof(int64_t)));
            if (res == NULL) break;
            beams = (int64_t *)PyByteArray_AS_STRING(res);
            cols = beams + total;
        }
    }
    PyBuffer_Release(&el); PyBuffer_Release(&beta);
    return res;
}

/* spin_azimuth(beam, column, beta, time_offset, step, period, az, time): the azimuth
   beta[beam] - step * column and firing time column * period + time_offset[beam] of
   spinning-sensor rays, as simulate.raycast._spinning_rays computes them. */
static PyObject *spin_azimuth(PyObject *self, PyObject *args) {
    PyObject *o[6];
    double step, period;
    if (!PyArg_ParseTuple(args, "OOOOddOO", &o[0], &o[1], &o[2], &o[3], &step, &period, &o[4], &o[5])) return NULL;
    bufs_t B;
    if (get_bufs(&B, o, "qqdddd", "rrrrww", 6, NULL, "expected float64 and int64 arrays") < 0) return NULL;
    const int64_t *beam = B.b[0].buf, *col = B.b[1].buf;
    const double *beta = B.b[2].buf, *toff = B.b[3].buf;
    double *az = B.b[4].buf, *tm = B.b[5].buf;
    const Py_ssize_t n = B.b[0].len / 8, nb = B.b[2].len / 8;
    const char *bad = NULL;
    if (B.b[1].len != n * 8 || B.b[4].len != n * 8 || B.b[5].len != n * 8 || B.b[3].len != nb * 8)
        bad = "expected (n,) beam, column, az, time and (beams,) beta, time_offset";
    for (Py_ssize_t i = 0; bad == NULL && i < n; i++)
        if (beam[i] < 0 || beam[i] >= nb) bad = "beam index out of range";
    for (Py_ssize_t i = 0; bad == NULL && i < n; i++) {
        const double c = (double)col[i];
        tm[i] = c * period + toff[beam[i]];
        az[i] = beta[beam[i]] - step * c;
    }
    release_bufs(&B);
    if (bad != NULL) { PyErr_SetString(PyExc_ValueError, bad); return NULL; }
    Py_RETURN_NONE;
}

/* spin_rays(beam, cos_az, sin_az, cos_el, sin_el, origin, rotate, dirs, origins): unit
   directions (cos_el cos_az, cos_el sin_az, sin_el) and, where rotate, the beam origins
   turned with the head (Rz(azimuth) @ origin), else zeros; (n, 3) float64 each. */
static PyObject *spin_rays(PyObject *self, PyObject *args) {
    PyObject *o[8];
    int rotate;
    if (!PyArg_ParseTuple(args, "OOOOOOpOO", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &rotate, &o[6], &o[7]))
        return NULL;
    bufs_t B;
    if (get_bufs(&B, o, "qddddddd", "rrrrrrww", 8, NULL, "expected float64 and int64 arrays") < 0) return NULL;
    const int64_t *beam = B.b[0].buf;
    const double *ca = B.b[1].buf, *sa = B.b[2].buf, *ce = B.b[3].buf, *se = B.b[4].buf, *org = B.b[5].buf;
    double *dirs = B.b[6].buf, *out = B.b[7].buf;
    const Py_ssize_t n = B.b[0].len / 8, nb = B.b[3].len / 8;
    const char *bad = NULL;
    if (B.b[1].len != n * 8 || B.b[2].len != n * 8 || B.b[4].len != nb * 8 || B.b[5].len != nb * 24
            || B.b[6].len != n * 24 || B.b[7].len != n * 24)
        bad = "expected (n,) beam, cos_az, sin_az, (beams,) cos_el, sin_el, (beams, 3) origin, (n, 3) outputs";
    for (Py_ssize_t i = 0; bad == NULL && i < n; i++)
        if (beam[i] < 0 || beam[i] >= nb) bad = "beam index out of range";
    for (Py_ssize_t i = 0; bad == NULL && i < n; i++) {
        const int64_t b = beam[i];
        const double c = ca[i], s = sa[i];
        dirs[3 * i] = ce[b] * c;
        dirs[3 * i + 1] = ce[b] * s;
        dirs[3 * i + 2] = se[b];
        if (rotate) {
            const double *p = org + 3 * b;
            out[3 * i] = c * p[0] - s * p[1];
            out[3 * i + 1] = s * p[0] + c * p[1];
            out[3 * i + 2] = p[2];
        } else {
            out[3 * i] = out[3 * i + 1] = out[3 * i + 2] = 0.0;
        }
    }
    release_bufs(&B);
    if (bad != NULL) { PyErr_SetString(PyExc_ValueError, bad); return NULL; }
    Py_RETURN_NONE;
}

/* numpy's order for floats: NaN after everything. */
static inline int before(double a, double b) { return a < b || (b != b && a == a); }

/* np.argmax: the first NaN, else the first maximum. */
static inline int argmax(const double *x, Py_ssize_t s) {
    int best = 0;
    for (int k = 1; k < s && x[best] == x[best]; k++)
        if (x[k] > x[best] || x[k] != x[k]) best = k;
    return best;
}

#define MAX_SUBRAYS 64

/* mix(dist, power, label, tri, weights, mix_distance, out_d, out_p, out_l, out_t, edge):
   the sub-returns of n beams (n * s rows, beam-major: float64 dist and power, int64 label
   and triangle row) merged into one return per beam, as simulate.noise.mix_footprint does
   for the beams with a sub-ray on a mesh (label >= 0), in the same order of operations
   (a stable sort by range, sums in that order, first maxima); a beam with none gets
   dist inf, power 0, label -1, triangle 0, no edge. Outputs: float64 out_d, out_p,
   int64 out_l, out_t and bool edge, (n,). */
static PyObject *mix(PyObject *self, PyObject *args) {
    PyObject *objs[10];
    double mix_distance;
    if (!PyArg_ParseTuple(args, "OOOOOdOOOOO", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4], &mix_distance,
                          &objs[5], &objs[6], &objs[7], &objs[8], &objs[9]))
        return NULL;
    static const char *const names[10] = {"dist", "power", "label", "tri", "weights",
                                          "out_d", "out_p", "out_l", "out_t", "edge"};
    bufs_t B;
    if (get_bufs(&B, objs, "ddqqdddqq?", "rrrrrwwwww", 10, names,
                 "expected float64 dist, power, weights, out_d, out_p; int64 label, tri, out_l, out_t; bool edge") < 0)
        return NULL;
    const Py_buffer *b = B.b;
    Py_ssize_t s = b[4].len / 8, n = b[5].len / 8;
    if (s < 1 || s > MAX_SUBRAYS || b[0].len != n * s * 8 || b[1].len != b[0].len || b[2].len != b[0].len
            || b[3].len != b[0].len || b[6].len != n * 8 || b[7].len != n * 8 || b[8].len != n * 8 || b[9].len != n) {
        release_bufs(&B);
        PyErr_SetString(PyExc_ValueError, "expected (n * s,) sub-returns, (s,) weights (s <= 64) and (n,) outputs");
        return NULL;
    }
    const double *dist = b[0].buf, *power = b[1].buf, *w = b[4].buf;
    const int64_t *label = b[2].buf, *tri = b[3].buf;
    double *out_d = b[5].buf, *out_p = b[6].buf;
    int64_t *out_l = b[7].buf, *out_t = b[8].buf;
    char *edge = b[9].buf;
    int idx[MAX_SUBRAYS], cluster[MAX_SUBRAYS], hit[MAX_SUBRAYS];
    double v[MAX_SUBRAYS], d[MAX_SUBRAYS], e[MAX_SUBRAYS], e_sum[MAX_SUBRAYS], ed_sum[MAX_SUBRAYS];
    int64_t lab[MAX_SUBRAYS];
    for (Py_ssize_t i = 0; i < n; i++) {
        const double *di = dist + i * s, *pi = power + i * s;
        const int64_t *li = label + i * s;
        int seen = 0;
        for (Py_ssize_t k = 0; k < s; k++) seen |= li[k] >= 0;
        if (!seen) {
            out_d[i] = INFINITY; out_p[i] = 0.0; out_l[i] = -1; out_t[i] = 0; edge[i] = 0;
            continue;
        }
        /* Insertion sort: stable, as argsort(kind="stable"). */
        for (int k = 0; k < s; k++) {
            int j = k;
            while (j > 0 && before(di[k], di[idx[j - 1]])) { idx[j] = idx[j - 1]; j--; }
            idx[j] = k;
        }
        for (int k = 0; k < s; k++) {
            d[k] = di[idx[k]];
            lab[k] = li[idx[k]];
            hit[k] = d[k] < INFINITY;
            e[k] = hit[k] ? pi[idx[k]] * w[idx[k]] : 0.0;
            cluster[k] = k == 0 ? 0 : cluster[k - 1] + !(d[k] - d[k - 1] <= mix_distance);
            e_sum[k] = 0.0;
            ed_sum[k] = 0.0;
        }
        for (int k = 0; k < s; k++) {
            e_sum[cluster[k]] += e[k];
            ed_sum[cluster[k]] += e[k] * (hit[k] ? d[k] : 0.0);
        }
        const int best = argmax(e_sum, s);
        const double p_out = e_sum[best];
        out_p[i] = p_out;
        out_d[i] = p_out > 0 ? ed_sum[best] / p_out : INFINITY;
        for (int k = 0; k < s; k++) v[k] = cluster[k] == best && hit[k] ? e[k] : -1.0;
        const int strongest = argmax(v, s);
        const int64_t l_out = lab[strongest];
        int straddle = 0;
        for (int k = 0; k < s; k++) straddle |= !(cluster[k] == best && hit[k] && lab[k] == l_out);
        out_l[i] = l_out;
        out_t[i] = tri[i * s + idx[strongest]];
        edge[i] = (char)straddle;
    }
    release_bufs(&B);
    Py_RETURN_NONE;
}

/* numpy's maximum, minimum (NaN wins) and clip to [0, 1] (NaN and -0.0 kept). */
static inline double np_max(double x, double c) { return isnan(x) ? x : (x > c ? x : c); }
static inline double np_min(double x, double c) { return isnan(x) ? x : (x < c ? x : c); }
static inline double np_clip01(double x) { return isnan(x) ? x : (x < 0.0 ? 0.0 : (x > 1.0 ? 1.0 : x)); }

/* signal(reflectivity, index, cos, dist, out): noise.return_signal of each sub-ray,
   reflectivity[index] * |cos| / max(dist, 1e-6)^2 (0 where dist is not finite), the
   reflectivity table indexed as numpy does (a negative index from the end). float64
   reflectivity, cos, dist, out and int64 index. */
static PyObject *signal_(PyObject *self, PyObject *args) {
    PyObject *objs[5];
    if (!PyArg_ParseTuple(args, "OOOOO", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4])) return NULL;
    static const char *const names[5] = {"reflectivity", "index", "cos", "dist", "out"};
    bufs_t B;
    if (get_bufs(&B, objs, "dqddd", "rrrrw", 5, names, "signal: expected float64 arrays and an int64 index") < 0)
        return NULL;
    const Py_ssize_t nr = B.b[0].len / 8, n = B.b[1].len / 8;
    const char *bad = NULL;
    if (B.b[2].len != n * 8 || B.b[3].len != n * 8 || B.b[4].len != n * 8) bad = "signal: expected (n,) arrays";
    const double *refl = B.b[0].buf, *cosi = B.b[2].buf, *dist = B.b[3].buf;
    const int64_t *index = B.b[1].buf;
    double *out = B.b[4].buf;
    for (Py_ssize_t i = 0; bad == NULL && i < n; i++) {
        const int64_t k = index[i] < 0 ? index[i] + nr : index[i];
        if (k < 0 || k >= nr) { bad = "signal: index out of the reflectivity table"; break; }
        if (!isfinite(dist[i])) { out[i] = 0.0; continue; }
        const double m = np_max(dist[i], 1e-6);
        out[i] = refl[k] * fabs(cosi[i]) / (m * m);
    }
    release_bufs(&B);
    if (bad != NULL) {
        PyErr_SetString(PyExc_ValueError, bad);
        return NULL;
    }
    Py_RETURN_NONE;
}

/* returns(dist, power, offset, beam, bias, got, d, p, reported, b) -> m: the rays with a
   return (finite dist), as simulate.scan.Scanner.scan gathers them before the noise: their
   indices got, dist d, power p, reported = dist + offset and the beam's bias (bias[beam],
   the per-laser table; skipped where bias is empty). float64 dist, power, offset and int64
   beam (n,); outputs of capacity n, the first m written. */
static PyObject *returns(PyObject *self, PyObject *args) {
    PyObject *objs[10];
    if (!PyArg_ParseTuple(args, "OOOOOOOOOO", &objs[0], &objs[1], &objs[2], &objs[3], &objs[4], &objs[5],
                          &objs[6], &objs[7], &objs[8], &objs[9]))
        return NULL;
    static const char *const names[10] = {"dist", "power", "offset", "beam", "bias", "got", "d", "p",
                                          "reported", "b"};
    bufs_t B;
    if (get_bufs(&B, objs, "dddqdqdddd", "rrrrrwwwww", 10, names,
                 "expected float64 dist, power, offset, bias and int64 beam; int64 got and float64 outputs") < 0)
        return NULL;
    const Py_buffer *b = B.b;
    const Py_ssize_t n = b[0].len / 8, nb = b[4].len / 8;
    const char *bad = NULL;
    if (b[1].len != n * 8 || b[2].len != n * 8 || b[3].len != n * 8)
        bad = "expected (n,) dist, power, offset and beam";
    for (int k = 5; bad == NULL && k < 10; k++)
        if (b[k].len < n * 8) bad = "outputs need room for n returns";
    const double *dist = b[0].buf, *power = b[1].buf, *offset = b[2].buf, *bias = b[4].buf;
    const int64_t *beam = b[3].buf;
    int64_t *got = b[5].buf;
    double *d = b[6].buf, *p = b[7].buf, *rep = b[8].buf, *bo = b[9].buf;
    Py_ssize_t m = 0;
    for (Py_ssize_t i = 0; bad == NULL && i < n; i++) {
        if (!isfinite(dist[i])) continue;
        if (nb > 0 && (beam[i] < 0 || beam[i] >= nb)) { bad = "beam: index out of the bias table"; break; }
        got[m] = i;
        d[m] = dist[i];
        p[m] = power[i];
        rep[m] = dist[i] + offset[i];
        if (nb > 0) bo[m] = bias[beam[i]];
        m++;
    }
    release_bufs(&B);
    if (bad != NULL) {
        PyErr_SetString(PyExc_ValueError, bad);
        return NULL;
    }
    return PyLong_FromSsize_t(m);
}

/* The noise model of simulate.noise for one frame's m returns, split around the steps that
   stay in numpy (np.log, np.interp, np.exp and the generator's draws, whose SIMD versions
   may round differently from libm): noise_pre, then numpy's log/interp/exp, noise_mid,
   numpy's exp and draws, noise_post. Each step repeats numpy's float64 operations in order;
   numpy's maximum, minimum and clip keep NaN, and clip keeps -0.0 (simulate.scan checks
   all of this against the numpy path once per process before using it). */


/* noise_pre(power, dist, snr_scale, gain, neg_attenuation, out): out (4, m) = snr
   (power * snr_scale: noise.snr), max(snr, 1e-300) (range_sigma's log argument),
   max(power * gain, 1e-300) (detection_probability's) and -attenuation * dist
   (intensity's exp argument). */
static PyObject *noise_pre(PyObject *self, PyObject *args) {
    PyObject *objs[3];
    double snr_scale, gain, neg_att;
    if (!PyArg_ParseTuple(args, "OOdddO", &objs[0], &objs[1], &snr_scale, &gain, &neg_att, &objs[2])) return NULL;
    static const char *const names[3] = {"power", "dist", "out"};
    bufs_t B;
    if (get_bufs(&B, objs, "ddd", "rrw", 3, names, "noise_pre: expected float64 arrays") < 0) return NULL;
    const Py_ssize_t m = B.b[0].len / 8;
    if (B.b[1].len != m * 8 || B.b[2].len != 4 * m * 8) {
        release_bufs(&B);
        PyErr_SetString(PyExc_ValueError, "noise_pre: expected (m,) power, dist and (4, m) out");
        return NULL;
    }
    const double *p = B.b[0].buf, *d = B.b[1].buf;
    double *snr = B.b[2].buf, *arg_sig = snr + m, *arg_det = snr + 2 * m, *arg_att = snr + 3 * m;
    for (Py_ssize_t i = 0; i < m; i++) {
        snr[i] = p[i] * snr_scale;
        arg_sig[i] = np_max(snr[i], 1e-300);
        arg_det[i] = np_max(p[i] * gain, 1e-300);
        arg_att[i] = neg_att * d[i];
    }
    release_bufs(&B);
    Py_RETURN_NONE;
}

/* noise_mid(log_snr, interp, log_det, log_snr0, log_sigma0, slope, log_threshold, softness,
   out): out (2, m) = range_sigma's log sigma (the interpolated table, its first segment's
   slope below it; skipped where log_snr is empty) and detection_probability's exp argument
   -min(max((log_det - log_threshold) / softness, -50), 50). */
static PyObject *noise_mid(PyObject *self, PyObject *args) {
    PyObject *objs[4];
    double l0, s0, slope, lthr, soft;
    if (!PyArg_ParseTuple(args, "OOOdddddO", &objs[0], &objs[1], &objs[2], &l0, &s0, &slope, &lthr, &soft, &objs[3]))
        return NULL;
    static const char *const names[4] = {"log_snr", "interp", "log_det", "out"};
    bufs_t B;
    if (get_bufs(&B, objs, "dddd", "rrrw", 4, names, "noise_mid: expected float64 arrays") < 0) return NULL;
    const Py_ssize_t m = B.b[2].len / 8, table = B.b[0].len > 0;
    if ((table && (B.b[0].len != m * 8 || B.b[1].len != m * 8)) || B.b[3].len != 2 * m * 8) {
        release_bufs(&B);
        PyErr_SetString(PyExc_ValueError, "noise_mid: expected (m,) inputs and (2, m) out");
        return NULL;
    }
    const double *x = B.b[0].buf, *y = B.b[1].buf, *ld = B.b[2].buf;
    double *ls = B.b[3].buf, *zneg = ls + m;
    for (Py_ssize_t i = 0; i < m; i++) {
        if (table) ls[i] = x[i] < l0 ? s0 + slope * (x[i] - l0) : y[i];
        zneg[i] = -np_min(np_max((ld[i] - lthr) / soft, -50.0), 50.0);
    }
    release_bufs(&B);
    Py_RETURN_NONE;
}

/* noise_post(reported, bias, sigma_exp, flat_sigma, max_sigma, z_range, resolution, power,
   dist, attenuation, snr, z_snr, z_intensity, keep_scale, det_exp, out): out (3, m) =
   the reported range (noise.noisy_range: + bias, + z_range * sigma where z_range is given,
   sigma = min(sigma_exp, max_sigma) or flat_sigma where sigma_exp is empty, then rounded to
   the resolution where it is > 0), the intensity (noise.intensity, its 1/SNR noise where
   z_snr is given and the flat noise z_intensity where given, each clipped to [0, 1]) and
   the detection probability keep_scale / (1 + det_exp). */
static PyObject *noise_post(PyObject *self, PyObject *args) {
    PyObject *objs[12];
    double flat_sigma, max_sigma, res, keep_scale;
    if (!PyArg_ParseTuple(args, "OOOddOdOOOOOOdOO", &objs[0], &objs[1], &objs[2], &flat_sigma, &max_sigma, &objs[3],
                          &res, &objs[4], &objs[5], &objs[6], &objs[7], &objs[8], &objs[9], &keep_scale, &objs[10],
                          &objs[11]))
        return NULL;
    static const char *const names[12] = {"reported", "bias", "sigma_exp", "z_range", "power", "dist", "attenuation",
                                           "snr", "z_snr", "z_intensity", "det_exp", "out"};
    bufs_t B;
    if (get_bufs(&B, objs, "dddddddddddd", "rrrrrrrrrrrw", 12, names, "noise_post: expected float64 arrays") < 0)
        return NULL;
    const Py_buffer *b = B.b;
    const Py_ssize_t m = b[0].len / 8;
    const int has_sigma = b[2].len > 0, has_zr = b[3].len > 0, has_snr = b[8].len > 0, has_zi = b[9].len > 0;
    int ok = b[1].len == m * 8 && b[4].len == m * 8 && b[5].len == m * 8 && b[6].len == m * 8
             && b[10].len == m * 8 && b[11].len == 3 * m * 8;
    ok = ok && (!has_sigma || b[2].len == m * 8) && (!has_zr || b[3].len == m * 8)
         && (!has_snr || (b[7].len == m * 8 && b[8].len == m * 8)) && (!has_zi || b[9].len == m * 8);
    if (!ok) {
        release_bufs(&B);
        PyErr_SetString(PyExc_ValueError, "noise_post: expected (m,) inputs (or empty where absent) and (3, m) out");
        return NULL;
    }
    const double *rep = b[0].buf, *bias = b[1].buf, *se = b[2].buf, *zr = b[3].buf, *p = b[4].buf, *d = b[5].buf;
    const double *ea = b[6].buf, *snr = b[7].buf, *zs = b[8].buf, *zi = b[9].buf, *ed = b[10].buf;
    double *out_r = b[11].buf, *out_i = out_r + m, *out_p = out_r + 2 * m;
    for (Py_ssize_t i = 0; i < m; i++) {
        double r = rep[i] + bias[i];
        if (has_zr) r += zr[i] * (has_sigma ? np_min(se[i], max_sigma) : flat_sigma);
        if (res > 0.0) r = rint(r / res) * res;
        out_r[i] = r;
        double v = np_clip01(p[i] * (d[i] * d[i]) * ea[i]);
        if (has_snr) v = np_clip01(v * (1.0 + zs[i] / snr[i]));
        if (has_zi) v = np_clip01(v + zi[i]);
        out_i[i] = v;
        out_p[i] = keep_scale / (1.0 + ed[i]);
    }
    release_bufs(&B);
    Py_RETURN_NONE;
}

/* finish(got, reported, intensity, u, p, min_range, max_range, offset, label, tri, edge,
   origins, dirs, beam, column, time, ring, parts, points, ring_out, column_out, time_out,
   reported_out, intensity_out, label_out, part_out, edge_out) -> k: the returns kept (u < p,
   where u and p are given, and min_range <= reported <= max_range), in order, as the Scan
   fields Scanner.scan makes of them: the lidar-frame point origin + (reported - offset) *
   dir, the ring (ring[beam], 0 without a table), int32 column, time, reported range,
   intensity, int32 label, parts[tri] and the edge flag (False without one). Per return
   (m,): int64 got, float64 reported, intensity, u, p (u and p may be empty); per ray (n,):
   float64 offset, time, (n, 3) origins, dirs, int64 label, tri, beam, column, bool edge
   (or empty); tables: int32 ring (or empty), int16 parts. Outputs of capacity m. */
static PyObject *finish(PyObject *self, PyObject *args) {
    PyObject *o[27];
    double min_r, max_r;
    if (!PyArg_ParseTuple(args, "OOOOOddOOOOOOOOOOOOOOOOOOOO", &o[0], &o[1], &o[2], &o[3], &o[4], &min_r, &max_r,
                          &o[7], &o[8], &o[9], &o[10], &o[11], &o[12], &o[13], &o[14], &o[15], &o[16], &o[17],
                          &o[18], &o[19], &o[20], &o[21], &o[22], &o[23], &o[24], &o[25], &o[26]))
        return NULL;
    /* The inputs, then the outputs: two groups of buffers (a bufs_t holds 24). */
    PyObject *in[16] = {o[0], o[1], o[2], o[3], o[4], o[7], o[8], o[9], o[10], o[11], o[12], o[13], o[14],
                        o[15], o[16], o[17]};
    PyObject *out[9] = {o[18], o[19], o[20], o[21], o[22], o[23], o[24], o[25], o[26]};
    static const char *const in_names[16] = {"got", "reported", "intensity", "u", "p", "offset", "label", "tri",
                                             "edge", "origins", "dirs", "beam", "column", "time", "ring", "parts"};
    static const char *const out_names[9] = {"points", "ring_out", "column_out", "time_out", "reported_out",
                                             "intensity_out", "label_out", "part_out", "edge_out"};
    bufs_t I, O;
    if (get_bufs(&I, in, "qddddd" "qq?dd" "qqdih", "rrrrrrrrrrrrrrrr", 16, in_names,
                 "finish: wrong input dtypes") < 0)
        return NULL;
    if (get_bufs(&O, out, "diiddd" "ih?", "wwwwwwwww", 9, out_names, "finish: wrong output dtypes") < 0) {
        release_bufs(&I);
        return NULL;
    }
    const Py_buffer *b = I.b, *ob = O.b;
    const Py_ssize_t m = b[0].len / 8, n = b[5].len / 8, nring = b[14].len / 4, nparts = b[15].len / 2;
    const int has_up = b[3].len > 0, has_edge = b[8].len > 0;
    const char *bad = NULL;
    if (b[1].len != m * 8 || b[2].len != m * 8 || (has_up && (b[3].len != m * 8 || b[4].len != m * 8)))
        bad = "finish: expected (m,) got, reported, intensity (and u, p)";
    else if (b[6].len != n * 8 || b[7].len != n * 8 || (has_edge && b[8].len != n) || b[9].len != n * 24
             || b[10].len != n * 24 || b[11].len != n * 8 || b[12].len != n * 8 || b[13].len != n * 8)
        bad = "finish: expected (n,) offset, label, tri, beam, column, time (and edge) and (n, 3) origins, dirs";
    else if (ob[0].len < m * 24 || ob[1].len < m * 4 || ob[2].len < m * 4 || ob[3].len < m * 8 || ob[4].len < m * 8
             || ob[5].len < m * 8 || ob[6].len < m * 4 || ob[7].len < m * 2 || ob[8].len < m)
        bad = "finish: outputs need room for m returns";
    const int64_t *got = b[0].buf, *label = b[6].buf, *tri = b[7].buf, *beam = b[11].buf, *column = b[12].buf;
    const double *rep = b[1].buf, *inten = b[2].buf, *u = b[3].buf, *pd = b[4].buf, *offset = b[5].buf;
    const double *org = b[9].buf, *dir = b[10].buf, *time = b[13].buf;
    const char *edge = b[8].buf;
    const int32_t *ring = b[14].buf;
    const int16_t *parts = b[15].buf;
    double *pts = ob[0].buf, *time_o = ob[3].buf, *rep_o = ob[4].buf, *inten_o = ob[5].buf;
    int32_t *ring_o = ob[1].buf, *col_o = ob[2].buf, *label_o = ob[6].buf;
    int16_t *part_o = ob[7].buf;
    char *edge_o = ob[8].buf;
    Py_ssize_t k = 0;
    for (Py_ssize_t i = 0; bad == NULL && i < m; i++) {
        const int keep = (!has_up || u[i] < pd[i]) && rep[i] >= min_r && rep[i] <= max_r;
        if (!keep) continue;
        const int64_t r = got[i];
        if (r < 0 || r >= n) { bad = "finish: got: ray index out of range"; break; }
        if (tri[r] < 0 || tri[r] >= nparts) { bad = "finish: tri: row out of the parts table"; break; }
        if (nring > 0 && (beam[r] < 0 || beam[r] >= nring)) { bad = "finish: beam: index out of the ring table"; break; }
        const double along = rep[i] - offset[r];
        for (int c = 0; c < 3; c++) pts[3 * k + c] = org[3 * r + c] + along * dir[3 * r + c];
        ring_o[k] = nring > 0 ? ring[beam[r]] : 0;
        col_o[k] = (int32_t)column[r];
        time_o[k] = time[r];
        rep_o[k] = rep[i];
        inten_o[k] = inten[i];
        label_o[k] = (int32_t)label[r];
        part_o[k] = parts[tri[r]];
        edge_o[k] = has_edge ? edge[r] : 0;
        k++;
    }
    release_bufs(&O);
    release_bufs(&I);
    if (bad != NULL) {
        PyErr_SetString(PyExc_ValueError, bad);
        return NULL;
    }
    return PyLong_FromSsize_t(k);
}

static PyMethodDef methods[] = {
    {"skin_kernel", skin_kernel_py, METH_VARARGS,
     "skin_kernel([name]): the skinning loop in use ('avx2' or 'baseline'); with a name, use that one."},
    {"skin", skin, METH_VARARGS,
     "skin(indptr, indices, data, M, out): the CSR product Q @ M written as out (T, V, 3), "
     "bit for bit scipy's (V, 3T) result."},
    {"intersect16", intersect16, METH_VARARGS,
     "intersect16(fn, scene, origins, dirs, tnear, tfar, out): first hits of (n, 3) float64 rays "
     "into out (3, n) uint32 (t bits, geomID, primID), 16 rays per rtcIntersect16 call."},
    {"perturb", perturb, METH_VARARGS,
     "perturb(dirs, tu, tv, scale, out): sub-ray directions as simulate.noise.perturb_directions; "
     "False (nothing written) near the vertical."},
    {"max_step2", max_step2, METH_VARARGS,
     "max_step2(deltas): per segment of (K-1, V, 3) keyframe deltas, the largest squared "
     "displacement (float64 sums)."},
    {"keyframe_scan", keyframe_scan, METH_VARARGS,
     "keyframe_scan(vertices, box): the keyframes' bounding box written, and a coarse bound "
     "on each segment's squared vertex displacement returned."},
    {"keyframe_steps", keyframe_steps, METH_VARARGS,
     "keyframe_steps(vertices): max_step2 of the keyframes' deltas, without the deltas."},
    {"interpolate", interpolate, METH_VARARGS,
     "interpolate(x0, x1, w, out): out = x0 + float32(w) * (x1 - x0) in float32."},
    {"spin_azimuth", spin_azimuth, METH_VARARGS,
     "spin_azimuth(beam, column, beta, time_offset, step, period, az, time): azimuth and firing "
     "time of spinning-sensor rays."},
    {"spin_rays", spin_rays, METH_VARARGS,
     "spin_rays(beam, cos_az, sin_az, cos_el, sin_el, origin, rotate, dirs, origins): directions "
     "and beam origins of spinning-sensor rays."},
    {"window", window, METH_VARARGS,
     "window(elevation, beta, e0, e1, mid, lo_a, hi_a, step, runs): beams and columns of a spinning "
     "sensor inside an azimuth/elevation box, as int64 [beams..., columns...] bytes."},
    {"refine", refine, METH_VARARGS,
     "refine(dist, cos, geom, prim, origins, dirs, geoms): float64 hit distances (in place) and "
     "|cos(incidence)| of the hit triangles, as simulate.scan.Scanner._refine for one cast time."},
    {"noise_pre", noise_pre, METH_VARARGS, "noise_pre(...): the noise model's arguments of log and exp."},
    {"noise_mid", noise_mid, METH_VARARGS, "noise_mid(...): the noise model between its logs and exps."},
    {"noise_post", noise_post, METH_VARARGS, "noise_post(...): the noisy range, intensity and detection probability."},
    {"signal", signal_, METH_VARARGS, "signal(reflectivity, index, cos, dist, out): noise.return_signal per sub-ray."},
    {"returns", returns, METH_VARARGS,
     "returns(dist, power, offset, beam, bias, got, d, p, reported, b): the rays with a return, gathered."},
    {"finish", finish, METH_VARARGS,
     "finish(...): the kept returns as Scan fields (simulate.scan.Scanner.scan)."},
    {"mix", mix, METH_VARARGS,
     "mix(dist, power, label, tri, weights, mix_distance, out_d, out_p, out_l, out_t, edge): "
     "each beam's sub-returns merged as simulate.noise.mix_footprint."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "simulate._cast", NULL, -1, methods};

PyMODINIT_FUNC PyInit__cast(void) { return PyModule_Create(&module); }
