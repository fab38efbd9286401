/* The empty call the overhead is measured with (benchmarks/bench_functions.py). */
#ifdef BENCH_FLOAT
typedef float real;
#else
typedef double real;
#endif
int bench_noop(const real *x, const real *u, const real *p, real *out);
int bench_noop(const real *x, const real *u, const real *p, real *out)
{
    out[0] = x[0] + u[0] + p[0];
    return 0;
}
