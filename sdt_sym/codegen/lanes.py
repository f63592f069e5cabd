"""Lane kernels: a CasADi SX function evaluated at :data:`LANES` states at once.

The ``_batch`` entry points of ``<name>_dynamics.c`` run these kernels.  A kernel is
emitted from the function's own instruction list (``Function.n_instructions``,
``instruction_id``, ``instruction_input``, ``instruction_output``,
``instruction_constant``), the list CasADi's code generator prints as the scalar C,
one statement per instruction in the same order.  Every work variable of the scalar
code becomes a GCC vector of :data:`LANES` doubles (``vector_size``), each lane one
sample, so an addition, multiplication, subtraction, division or negation is one vector
operation over eight samples.  The samples' rows (the API's layout) are read and written
eight elements at a time and transposed in registers.  Each lane sees the IEEE
operations of the scalar code (no contraction into fused multiply-adds: the files are
compiled in ISO C mode, where GCC does not contract), and any other library function
(sqrt, pow, ...) is the scalar libm call, lane by lane, except sin and cos: libm's take
about half of the SDT's scalar inverse dynamics (perf), so the kernels compute them with
vector code (fdlibm's reduction and kernels, one reduction for a sin and cos of the
same value) that is within an ulp of libm's and differs from it in the last bit for
some 10 to 15 % of arguments.  A batch result is therefore within 1e-15 of the scalar
function's relative to that output's largest magnitude over the batch
(``tests/runtime/test_batch.py``), not equal to the bit.

The kernels are compiled for AVX-512F (``__attribute__((target("avx512f")))``, one
vector register a work variable) on x86-64 with GCC or Clang, and
``<name>_dynamics.c`` runs them only where the processor has AVX-512F
(``__builtin_cpu_supports``, asked at each call), so the committed C stays portable
and one compiled library serves every x86-64 machine.  Elsewhere (no AVX-512F, another
architecture or compiler, or ``SDT_SYM_SCALAR_BATCH`` defined) the batch loops over the
scalar function.  Baseline (SSE2) or AVX2 builds of the same kernels were measured:
GCC 12 takes 10 and 4 times longer to compile them than the AVX-512 build (56 s and
23 s against 5.7 s for a generic 7-DoF chain's hot file) for vectors split in four or
two.
"""
from __future__ import annotations

import math

import casadi as ca

__all__ = ["C_ATTRIBUTES", "LANES", "LANE_INSTRUCTION_LIMIT", "LANE_WORK_LIMIT", "lane_kernel", "lane_kernels", "lane_name", "lanes_supported"]

#: States per kernel call: one AVX-512 vector of doubles.
LANES = 8
#: A function whose work variables would take more stack than this (bytes, at
#: :data:`LANES` doubles each) gets no kernel; its batch loops over the scalar function.
LANE_WORK_LIMIT = 512 << 10
#: A function of more instructions than this gets no kernel either: GCC's time on the
#: kernels grows faster than on the scalar code (a generic 7-DoF chain's hot file: 4.7 s
#: against 2.3 s; its Coriolis file at -O1: 1.9 s against 0.8 s).
LANE_INSTRUCTION_LIMIT = 20_000

_OP = {getattr(ca, n): n[3:] for n in dir(ca) if n.startswith("OP_")}

#: Instructions that are one vector operation: C operator, arity.
_VECTOR = {"ADD": "+", "SUB": "-", "MUL": "*", "DIV": "/"}
#: Instructions evaluated lane by lane with the scalar C expression CasADi's
#: code generator prints for them (``x``, ``y``: the operands).
_PER_LANE = {
    "SIN": "sin({x})", "COS": "cos({x})", "TAN": "tan({x})", "ASIN": "asin({x})", "ACOS": "acos({x})", "ATAN": "atan({x})",
    "SINH": "sinh({x})", "COSH": "cosh({x})", "TANH": "tanh({x})", "ASINH": "asinh({x})", "ACOSH": "acosh({x})",
    "ATANH": "atanh({x})", "EXP": "exp({x})", "LOG": "log({x})", "SQRT": "sqrt({x})", "FABS": "fabs({x})",
    "FLOOR": "floor({x})", "CEIL": "ceil({x})", "ERF": "erf({x})", "EXPM1": "expm1({x})", "LOG1P": "log1p({x})",
    "POW": "pow({x}, {y})", "CONSTPOW": "pow({x}, {y})", "ATAN2": "atan2({x}, {y})", "FMIN": "fmin({x}, {y})",
    "FMAX": "fmax({x}, {y})", "HYPOT": "hypot({x}, {y})", "FMOD": "fmod({x}, {y})", "COPYSIGN": "copysign({x}, {y})",
    "LT": "(double)({x} < {y})", "LE": "(double)({x} <= {y})", "EQ": "(double)({x} == {y})", "NE": "(double)({x} != {y})",
    "NOT": "(double)(!{x})", "AND": "(double)({x} && {y})", "OR": "(double)({x} || {y})",
    "IF_ELSE_ZERO": "({x} ? {y} : 0)", "SIGN": "({x} < 0 ? -1. : {x} > 0 ? 1. : {x})",
}


def lane_name(function: ca.Function) -> str:
    """The C name of a function's kernel: ``<CasADi name>_lanes``."""
    return f"{function.name()}_lanes"


def _constant(x: float) -> str:
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "-INFINITY"
    return repr(float(x))


def lanes_supported(function: ca.Function) -> bool:
    """Whether :func:`lane_kernel` emits a kernel for ``function``: every instruction is
    one it knows, its work variables fit :data:`LANE_WORK_LIMIT` and it has at most
    :data:`LANE_INSTRUCTION_LIMIT` instructions.  A function without a kernel is batched
    by the loop over its scalar function."""
    if (not function.is_a("SXFunction") or int(function.sz_w()) * 8 * LANES > LANE_WORK_LIMIT
            or function.n_instructions() > LANE_INSTRUCTION_LIMIT):
        return False
    known = {"INPUT", "OUTPUT", "CONST", "ASSIGN", "NEG", "SQ", "TWICE", "INV", *_VECTOR, *_PER_LANE}
    return all(_OP.get(int(function.instruction_id(k))) in known for k in range(function.n_instructions()))


def _trig_pairs(function: ca.Function) -> dict[int, int]:
    """Instructions that take sin and cos of one value (the same work variable, not
    written in between), each mapped to its pair's number: the kernel computes both
    with one argument reduction at the first of them."""
    version: dict[int, int] = {}
    seen: dict[tuple[int, int], dict[str, int]] = {}
    for k in range(function.n_instructions()):
        op = _OP[int(function.instruction_id(k))]
        if op in ("SIN", "COS"):
            x = int(function.instruction_input(k)[0])
            seen.setdefault((x, version.get(x, 0)), {}).setdefault(op, k)
        if op != "OUTPUT":
            for o in function.instruction_output(k):
                version[int(o)] = version.get(int(o), 0) + 1
    pairs: dict[int, int] = {}
    for ops in seen.values():
        if len(ops) == 2:
            p = len(pairs) // 2
            pairs[ops["SIN"]] = pairs[ops["COS"]] = p
    return pairs


def _input_trig(function: ca.Function) -> dict[int, tuple[int, str, int, int]]:
    """The sin and cos instructions whose argument is an input element as read (a joint
    angle), each mapped to ``(slot, "sin" or "cos", input, element)``, one slot per
    distinct call: the kernel with libm's trigonometry makes these calls lane by lane in
    one loop before the rest, so that no vector work variable lives across them."""
    source: dict[int, tuple[int, int]] = {}
    slot: dict[tuple[str, int, int], int] = {}
    out: dict[int, tuple[int, str, int, int]] = {}
    for k in range(function.n_instructions()):
        op = _OP[int(function.instruction_id(k))]
        ins = [int(i) for i in function.instruction_input(k)]
        outs = [int(o) for o in function.instruction_output(k)]
        if op in ("SIN", "COS") and ins[0] in source:
            key = (op.lower(), *source[ins[0]])
            out[k] = (slot.setdefault(key, len(slot)), *key)
        if op == "OUTPUT":
            continue
        for o in outs:
            source.pop(o, None)
        if op == "INPUT":
            source[outs[0]] = (ins[0], ins[1])
    return out


def lane_kernel(function: ca.Function, pivots: bool = False, libm_trig: bool = False) -> str:
    """C of one kernel, ``int <name>_lanes(int m, const double *const *arg, double *const *res)``
    (``m`` below 1 is not allowed; the batch never passes one).

    It evaluates ``function`` at the ``m`` (1 to :data:`LANES`) samples that follow
    one another from ``arg[i]`` (input ``i``, a row of its length per sample) and
    writes output ``j`` the same way from ``res[j]``: the API's sample-major layout,
    read and written a row of eight elements at a time (masked loads and stores) and
    transposed in registers (inside the kernel, each work variable holds one element
    of the :data:`LANES` samples).  With
    ``pivots`` the last output of ``function`` is the ``L D L^T`` pivots, which are
    checked, not written.

    It returns a bit per sample (bit ``l`` for sample ``l``) whose results the caller
    must compute with the scalar function, which checks them: an input element that
    is not finite, a pivot that is not positive, a sin or cos argument beyond the
    vector reduction's range.  Every other sample's outputs are written.

    With ``libm_trig`` sin and cos are libm's, lane by lane, like every other library
    function: the kernel's results are then the scalar function's to the bit (each lane
    the same IEEE operations and the same libm calls, in the same order), at the cost of
    the scalar sin and cos.  The closed-loop engine's lanes use it (``<name>_simulate_lanes``)."""
    if not lanes_supported(function):
        raise ValueError(f"{function.name()}: no lane kernel (an instruction without a lane form, or too large)")
    nw = max(1, int(function.sz_w()))
    pairs = {} if libm_trig else _trig_pairs(function)
    n_in, n_out = function.n_in(), function.n_out()
    piv = n_out - 1 if pivots else None
    lines = [f"LANE_TARGETS int {lane_name(function)}(int m, const double *const *arg, double *const *res) {{",
             "  const __mmask8 live_ = (__mmask8)((1u << m) - 1u);",
             "  LaneI far_ = {0};"]
    names = [f"w{k}" for k in range(nw)] + [f"{t}{p}" for p in sorted(set(pairs.values())) for t in "sc"]
    for k in range(0, len(names), 12):
        lines.append("  Lane " + ", ".join(names[k:k + 12]) + ";")
    for i in range(n_in):
        lines.append(f"  Lane x{i}_[{max(1, int(function.nnz_in(i)))}];")
    for j in range(n_out):
        if j != piv:
            lines.append(f"  Lane y{j}_[{max(1, int(function.nnz_out(j)))}];")
    lines.append("  int k_;")
    lines.append("  (void)arg; (void)res; (void)live_;")
    # every input element gathered once; a lane with one that is not finite is flagged (x - x is 0 only for finite x)
    for i in range(n_in):
        nz = int(function.nnz_in(i))
        lines.append(f"  for (k_ = 0; k_ < {nz}; k_ += 8) Lane_load_rows(x{i}_ + k_, arg[{i}] + k_, {nz}, m, "
                     f"{nz} - k_ < 8 ? {nz} - k_ : 8);")
        lines.append(f"  for (k_ = 0; k_ < {nz}; ++k_) far_ |= ~(x{i}_[k_] - x{i}_[k_] == LANE_ALL(0.));")
    hoisted = _input_trig(function) if libm_trig else {}
    if hoisted:                 # libm's sin and cos of input elements, every lane in one loop up front
        slots = sorted(set(hoisted.values()), key=lambda v: v[0])
        lines.append("  Lane " + ", ".join(f"h{n}_" for n, *_ in slots) + ";")
        lines.append("  { int l_; for (l_ = 0; l_ < LANES; ++l_) {")
        lines += [f"    h{n}_[l_] = {fn}(x{i}_[{j}][l_]);" for n, fn, i, j in slots]
        lines.append("  } }")
    done = set()
    for k in range(function.n_instructions()):
        op = _OP[int(function.instruction_id(k))]
        ins = [int(i) for i in function.instruction_input(k)]
        outs = [int(o) for o in function.instruction_output(k)]
        if k in hoisted:
            lines.append(f"  w{outs[0]} = h{hoisted[k][0]}_;")
        elif op == "INPUT":
            lines.append(f"  w{outs[0]} = x{ins[0]}_[{ins[1]}];")
        elif op == "OUTPUT" and outs[0] == piv:
            lines.append(f"  far_ |= ~(w{ins[0]} > LANE_ALL(0.));")
        elif op == "OUTPUT":
            lines.append(f"  y{outs[0]}_[{outs[1]}] = w{ins[0]};")
        elif op == "CONST":
            lines.append(f"  w{outs[0]} = LANE_ALL({_constant(float(function.instruction_constant(k)))});")
        elif op == "ASSIGN":
            lines.append(f"  w{outs[0]} = w{ins[0]};")
        elif op == "NEG":
            lines.append(f"  w{outs[0]} = -w{ins[0]};")
        elif op == "SQ":
            lines.append(f"  w{outs[0]} = w{ins[0]} * w{ins[0]};")
        elif op == "TWICE":
            lines.append(f"  w{outs[0]} = LANE_ALL(2.) * w{ins[0]};")
        elif op == "INV":
            lines.append(f"  w{outs[0]} = LANE_ALL(1.) / w{ins[0]};")
        elif op in ("SIN", "COS") and k in pairs:
            p = pairs[k]
            if p not in done:       # the first of the two: both at once, one argument reduction
                lines.append(f"  Lane_sincos(&s{p}, &c{p}, &w{ins[0]}, &far_);")
                done.add(p)
            lines.append(f"  w{outs[0]} = {'s' if op == 'SIN' else 'c'}{p};")
        elif op in ("SIN", "COS") and not libm_trig:
            lines.append(f"  Lane_{op.lower()}(&w{outs[0]}, &w{ins[0]}, &far_);")
        elif op in _VECTOR:
            lines.append(f"  w{outs[0]} = w{ins[0]} {_VECTOR[op]} w{ins[1]};")
        else:
            expr = _PER_LANE[op].format(x=f"w{ins[0]}[l_]", y=f"w{ins[1]}[l_]" if len(ins) > 1 else "")
            lines.append(f"  LANE_EACH(w{outs[0]}[l_] = {expr});")
    for j in range(n_out):
        if j != piv:
            nz = int(function.nnz_out(j))
            lines.append(f"  for (k_ = 0; k_ < {nz}; k_ += 8) Lane_store_rows(res[{j}] + k_, {nz}, m, y{j}_ + k_, "
                         f"{nz} - k_ < 8 ? {nz} - k_ : 8);")
    lines += ["  return (int)(_mm512_cmpneq_epi64_mask((__m512i)far_, _mm512_setzero_si512()) & live_);", "}"]
    return "\n".join(lines)


#: Every GCC attribute the kernels' C holds, word for word (the generated code has no other:
#: ``tests/codegen/test_free_text.py`` checks that a model's text cannot add one).
C_ATTRIBUTES = ('__attribute__((vector_size(LANES * sizeof(double))))',
                '__attribute__((vector_size(LANES * sizeof(long long))))',
                '__attribute__((target("avx512f")))', '__attribute__((always_inline, target("avx512f")))')

#: The C that every file of kernels starts with.
PRELUDE = f"""/* Lane kernels (sdt_sym.codegen.lanes): each function below evaluates the function of
 * the same name without _lanes at up to {LANES} consecutive samples at once (the API's
 * layout, a row per sample), one AVX-512 vector a work variable: the scalar code's IEEE
 * operations lane by lane, but sin and cos by the vector code below, within an ulp of
 * libm's. */
#if defined(__GNUC__) && defined(__x86_64__) && defined(__has_attribute) && !defined(SDT_SYM_SCALAR_BATCH)
#if __has_attribute(target)
#define SDT_SYM_LANES {LANES}
#endif
#endif
#ifdef SDT_SYM_LANES
#include <immintrin.h>
#define LANES SDT_SYM_LANES
typedef double Lane __attribute__((vector_size(LANES * sizeof(double))));
#define LANE_ALL(c) ((Lane){{{", ".join(["c"] * LANES)}}})
#define LANE_EACH(stmt) do {{ int l_; for (l_ = 0; l_ < LANES; ++l_) stmt; }} while (0)
/* AVX-512F only: the caller checks the processor (__builtin_cpu_supports) */
#define LANE_TARGETS __attribute__((target("avx512f")))
/* inlined into each kernel, so that it runs with the kernel's vectors */
#define LANE_INLINE static inline __attribute__((always_inline, target("avx512f")))

/* An 8 x 8 transpose: r[i][j] to r[j][i] (three rounds of two-input shuffles). */
LANE_INLINE void Lane_transpose(Lane *r) {{
  const __m512i lo2 = _mm512_setr_epi64(0, 1, 8, 9, 4, 5, 12, 13), hi2 = _mm512_setr_epi64(2, 3, 10, 11, 6, 7, 14, 15);
  const __m512i lo4 = _mm512_setr_epi64(0, 1, 2, 3, 8, 9, 10, 11), hi4 = _mm512_setr_epi64(4, 5, 6, 7, 12, 13, 14, 15);
  __m512d a[8], b[8];
  int k;
  for (k = 0; k < 8; k += 2) {{
    a[k] = _mm512_unpacklo_pd((__m512d)r[k], (__m512d)r[k + 1]);
    a[k + 1] = _mm512_unpackhi_pd((__m512d)r[k], (__m512d)r[k + 1]);
  }}
  for (k = 0; k < 8; k += 4) {{
    b[k] = _mm512_permutex2var_pd(a[k], lo2, a[k + 2]);
    b[k + 2] = _mm512_permutex2var_pd(a[k], hi2, a[k + 2]);
    b[k + 1] = _mm512_permutex2var_pd(a[k + 1], lo2, a[k + 3]);
    b[k + 3] = _mm512_permutex2var_pd(a[k + 1], hi2, a[k + 3]);
  }}
  for (k = 0; k < 4; ++k) {{
    r[k] = (Lane)_mm512_permutex2var_pd(b[k], lo4, b[k + 4]);
    r[k + 4] = (Lane)_mm512_permutex2var_pd(b[k], hi4, b[k + 4]);
  }}
}}
/* x[0 .. count-1] (count <= 8): elements e .. e+count-1 of the m samples whose rows
 * (stride doubles apart) start at base + e, one Lane an element; a lane past m repeats
 * sample m - 1. */
LANE_INLINE void Lane_load_rows(Lane *x, const double *base, int stride, int m, int count) {{
  const __mmask8 keep = (__mmask8)((1u << count) - 1u);
  Lane r[8];
  int l;
  for (l = 0; l < 8; ++l)
    r[l] = (Lane)_mm512_maskz_loadu_pd(keep, base + (long)(l < m ? l : m - 1) * stride);
  Lane_transpose(r);
  for (l = 0; l < count; ++l) x[l] = r[l];
}}
/* The inverse: y[0 .. count-1] into the rows of the m samples. */
LANE_INLINE void Lane_store_rows(double *base, int stride, int m, const Lane *y, int count) {{
  const __mmask8 keep = (__mmask8)((1u << count) - 1u);
  Lane r[8];
  int l;
  for (l = 0; l < 8; ++l) r[l] = l < count ? y[l] : LANE_ALL(0.);
  Lane_transpose(r);
  for (l = 0; l < m; ++l) _mm512_mask_storeu_pd(base + (long)l * stride, keep, (__m512d)r[l]);
}}
/* sin and cos over the lanes, within an ulp of libm's (the 1e-15 bound of the batch
 * tests): the argument reduced by pi/2 in three parts with its tail (fdlibm's
 * __ieee754_rem_pio2, all three iterations), then fdlibm's __kernel_sin and
 * __kernel_cos (Sun Microsystems, 1993: "Permission to use, copy, modify, and
 * distribute this software is freely granted, provided that this notice is
 * preserved.").  A lane whose argument is not finite or beyond LANE_TRIG_MAX is
 * flagged in *far: the kernel returns those lanes, which the batch then evaluates
 * with the scalar function (libm's sin and cos). */
typedef long long LaneI __attribute__((vector_size(LANES * sizeof(long long))));
#define LANE_TRIG_MAX 4.0e5
LANE_INLINE void Lane_reduce(const Lane *x, Lane *y0, Lane *y1, LaneI *n) {{
  const Lane big = LANE_ALL(6755399441055744.0);  /* 1.5 * 2^52: adding it rounds to an integer */
  const Lane fn = (*x * LANE_ALL(6.36619772367581382433e-01) + big) - big;
  Lane t, r, w;
  r = *x - fn * LANE_ALL(1.57079632673412561417e+00);     /* pio2_1, exact */
  t = r;                                                  /* second and third iterations */
  w = fn * LANE_ALL(6.07710050630396597660e-11);          /* pio2_2 */
  r = t - w;
  w = fn * LANE_ALL(2.02226624879595063154e-21) - ((t - r) - w);   /* pio2_2t */
  t = r;
  w = fn * LANE_ALL(2.02226624871116645580e-21);          /* pio2_3 */
  r = t - w;
  w = fn * LANE_ALL(8.47842766036889956997e-32) - ((t - r) - w);   /* pio2_3t */
  *y0 = r - w;
  *y1 = (r - *y0) - w;
  *n = __builtin_convertvector(fn, LaneI);
}}
LANE_INLINE void Lane_ksin(Lane *out, const Lane *px, const Lane *py) {{
  const Lane x = *px, y = *py, z = x * x, v = z * x;
  const Lane r = LANE_ALL(8.33333333332248946124e-03) + z * (LANE_ALL(-1.98412698298579493134e-04) +
                 z * (LANE_ALL(2.75573137070700676789e-06) + z * (LANE_ALL(-2.50507602534068634195e-08) +
                 z * LANE_ALL(1.58969099521155010221e-10))));
  *out = x - ((z * (LANE_ALL(0.5) * y - v * r) - y) - v * LANE_ALL(-1.66666666666666324348e-01));
}}
LANE_INLINE void Lane_kcos(Lane *out, const Lane *px, const Lane *py) {{
  const Lane x = *px, y = *py, z = x * x, w2 = z * z;
  const Lane r = z * (LANE_ALL(4.16666666666666019037e-02) + z * (LANE_ALL(-1.38888888888741095749e-03) +
                 z * LANE_ALL(2.48015872894767294178e-05))) + w2 * w2 * (LANE_ALL(-2.75573143513906633035e-07) +
                 z * (LANE_ALL(2.08757232129817482790e-09) + z * LANE_ALL(-1.13596475577881948265e-11)));
  const Lane hz = LANE_ALL(0.5) * z, w = LANE_ALL(1.0) - hz;
  *out = w + (((LANE_ALL(1.0) - w) - hz) + (z * r - x * y));
}}
/* a where the mask m is all ones, else b */
#define LANE_PICK(m, a, b) ((Lane)(((LaneI)(a) & (m)) | ((LaneI)(b) & ~(m))))
/* sin x and cos x: quadrant n of the reduced y, sin x = (s, c, -s, -c)[n & 3] and
 * cos x = (c, -s, -c, s)[n & 3], with s = sin y, c = cos y. */
LANE_INLINE void Lane_sincos(Lane *so, Lane *co, const Lane *x, LaneI *far) {{
  Lane y0, y1, s, c, vs, vc;
  LaneI n, odd;
  Lane_reduce(x, &y0, &y1, &n);
  Lane_ksin(&s, &y0, &y1);
  Lane_kcos(&c, &y0, &y1);
  odd = -(n & 1);
  vs = LANE_PICK(odd, c, s);
  vc = LANE_PICK(odd, s, c);
  vs = LANE_PICK(-((n >> 1) & 1), -vs, vs);
  vc = LANE_PICK(-(((n + 1) >> 1) & 1), -vc, vc);
  *far |= ~((*x >= LANE_ALL(-LANE_TRIG_MAX)) & (*x <= LANE_ALL(LANE_TRIG_MAX)));
  *so = vs;
  *co = vc;
}}
LANE_INLINE void Lane_sin(Lane *out, const Lane *x, LaneI *far) {{ Lane c; Lane_sincos(out, &c, x, far); }}
LANE_INLINE void Lane_cos(Lane *out, const Lane *x, LaneI *far) {{ Lane s; Lane_sincos(&s, out, x, far); }}
"""


def lane_kernels(functions: list[tuple], libm_trig: bool = False) -> str:
    """The kernels of every ``(function, pivots)`` or ``(function, pivots, libm_trig)`` (:func:`lane_kernel`,
    with ``libm_trig`` unless the tuple gives its own) that :func:`lanes_supported` accepts, with
    :data:`PRELUDE`; empty when there is none."""
    bodies = [lane_kernel(f, p, rest[0] if rest else libm_trig) for f, p, *rest in functions if lanes_supported(f)]
    if not bodies:
        return ""
    protos = [f"LANE_TARGETS int {lane_name(f)}(int m, const double *const *arg, double *const *res);"
              for f, *_ in functions if lanes_supported(f)]
    return PRELUDE + "\n".join(protos) + "\n\n" + "\n\n".join(bodies) + "\n#endif\n"
