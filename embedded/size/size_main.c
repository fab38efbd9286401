/* The smallest program that uses the stepper: what a firmware needs to step the model
 * (config_default, init, step).  Linked with --gc-sections it keeps exactly the generated
 * functions the stepper reaches; `make size` measures them (tools/size_report.py).
 * Inputs and outputs go through volatile objects so that nothing is optimised away. */
#include WMRGEN_HYBRID_HEADER /* -DWMRGEN_HYBRID_HEADER='"wmrgen_<model>_hybrid_f.h"' (the Makefile) */

#define CAT2(a, b) a##b
#define CAT(a, b) CAT2(a, b)
#ifdef WMRGEN_DOUBLE
typedef double real;
#define FN(name) CAT(WMRGEN_PREFIX, name)
#else
typedef float real;
#define FN(name) CAT(CAT(WMRGEN_PREFIX, name), _f)
#endif

volatile real torque[2];
volatile real sink;

int main(void)
{
    FN(_config) cfg;
    FN(_state) st;
    real x0[sizeof st.x / sizeof st.x[0]] = {0};
    real u[2];
    int k, status;
    u[0] = torque[0];
    u[1] = torque[1];
    FN(_config_default)(&cfg);
    status = FN(_init)(&cfg, &st, x0, u);
    for (k = 0; k < 1000 && (status & 15) <= 1; ++k) {
        u[0] = torque[0];
        u[1] = torque[1];
        status = FN(_step)(&cfg, &st, u, (real)1e-3);
    }
    sink = st.x[0];
    return status & 15;
}
