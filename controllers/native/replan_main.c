/*
 * replan_main.c - one NMPC re-plan without Python: IPOPT on the re-plan's collocation NLP, as CasADi-generated C.
 *
 * controllers/replan_program.py writes the solver of controllers/replan.py ShrinkingHorizonPlanner (CasADi's
 * code generation of its IPOPT nlpsol) to replan_solver.c and compiles this file, which includes it, into one
 * program,
 *
 *     replan INPUTS OUTPUTS
 *
 * which reads one re-plan's NLP inputs from INPUTS, runs the solver on them and writes its answer to OUTPUTS.
 * By hand, in a folder holding both sources (CASADI: the casadi package's folder, with include/ and libipopt;
 * add -DREPLAN_WARM=1 for a solver generated for a primal-dual warm start):
 *
 *     gcc -O2 -I$CASADI/include -I. replan_main.c -o replan -L$CASADI -lipopt -Wl,-rpath,$CASADI -lm
 *
 * Both files are little-endian, 8-byte words (controllers/replan_program.py writes and reads them):
 *
 *     INPUTS:  "TMM3MRPI", int64 version (2), nx, ng, np, warm (0: a cold start, 1: a primal-dual warm start),
 *              then float64 x0[nx] (the guess), p[np], lbx[nx], ubx[nx], lbg[ng], ubg[ng],
 *              and, for a warm start, lam_x0[nx], lam_g0[ng]; nothing after.
 *     OUTPUTS: "TMM3MRPO", int64 version (2), nx, ng, np, status (IPOPT's ApplicationReturnStatus),
 *              iterations, success (1: converged, acceptable or feasible point, as CasADi counts success),
 *              char status_name[48] (NUL-padded), float64 solve_time_s (wall time of the solver call),
 *              then float64 x[nx], f, g[ng], lam_x[nx] (IPOPT's bound multipliers), lam_g[ng] (CasADi's signs);
 *              a re-plan's solver computes no lam_p (ocp/collocation.py solve, receding), so none is written.
 *
 * Exit status: 0 when the solver ran (whatever IPOPT's status: it is in OUTPUTS and on stdout), 2 for bad usage
 * or inputs (a missing or unreadable file, another format, sizes or start than this solver's), 3 when OUTPUTS
 * cannot be written, 1 when the solver itself fails (out of memory, an evaluation error). Messages go to stderr.
 *
 * The iteration count is IPOPT's last iteration number (CasADi's stats["iter_count"]): the generated code keeps
 * no count, so IpoptSolve is wrapped to install an intermediate callback that records it.
 *
 * Compile-time settings: REPLAN_FUNCTION, the generated solver's name (default min_time), and REPLAN_WARM, the
 * start it was generated for (0 or 1; default 0).
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <coin-or/IpStdCInterface.h>

#ifndef REPLAN_FUNCTION
#define REPLAN_FUNCTION min_time
#endif
#ifndef REPLAN_WARM
#define REPLAN_WARM 0
#endif
#define CONCAT_(a, b) a##b
#define CONCAT(a, b) CONCAT_(a, b)
#define SOLVER(suffix) CONCAT(REPLAN_FUNCTION, suffix)

#define FORMAT_VERSION 2
#define HEADER_WORDS 5       /* after the magic: version, nx, ng, np, warm */
#define STATUS_NAME_BYTES 48
#define N_IN 8               /* x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0 */
#define N_OUT 6              /* x, f, g, lam_x, lam_g, lam_p (empty: not computed) */
#define N_WRITTEN 5          /* all but lam_p */

#define EXIT_INPUT 2
#define EXIT_OUTPUT 3
#define EXIT_SOLVER 1

static ipindex last_iteration = 0;

/* IPOPT calls this once per iteration (0 first): the last number seen is the iteration count. */
static bool record_iteration(ipindex alg_mod, ipindex iter_count, ipnumber obj_value, ipnumber inf_pr,
                             ipnumber inf_du, ipnumber mu, ipnumber d_norm, ipnumber regularization_size,
                             ipnumber alpha_du, ipnumber alpha_pr, ipindex ls_trials, UserDataPtr user_data) {
    (void) alg_mod; (void) obj_value; (void) inf_pr; (void) inf_du; (void) mu; (void) d_norm;
    (void) regularization_size; (void) alpha_du; (void) alpha_pr; (void) ls_trials; (void) user_data;
    last_iteration = iter_count;
    return true;
}

static enum ApplicationReturnStatus last_status = Internal_Error;

/* IpoptSolve as the generated code calls it, with the iteration callback installed and the status kept. */
static enum ApplicationReturnStatus counted_ipopt_solve(IpoptProblem problem, ipnumber* x, ipnumber* g,
                                                        ipnumber* obj_val, ipnumber* mult_g, ipnumber* mult_x_L,
                                                        ipnumber* mult_x_U, UserDataPtr user_data) {
    last_iteration = 0;
    SetIntermediateCallback(problem, record_iteration);
    last_status = IpoptSolve(problem, x, g, obj_val, mult_g, mult_x_L, mult_x_U, user_data);
    return last_status;
}

#define IpoptSolve counted_ipopt_solve
#include "replan_solver.c"
#undef IpoptSolve

/* IPOPT's name for a return status (its enum's, as CasADi's stats["return_status"]). */
static const char* status_name(enum ApplicationReturnStatus status) {
    switch (status) {
        case Solve_Succeeded: return "Solve_Succeeded";
        case Solved_To_Acceptable_Level: return "Solved_To_Acceptable_Level";
        case Infeasible_Problem_Detected: return "Infeasible_Problem_Detected";
        case Search_Direction_Becomes_Too_Small: return "Search_Direction_Becomes_Too_Small";
        case Diverging_Iterates: return "Diverging_Iterates";
        case User_Requested_Stop: return "User_Requested_Stop";
        case Feasible_Point_Found: return "Feasible_Point_Found";
        case Maximum_Iterations_Exceeded: return "Maximum_Iterations_Exceeded";
        case Restoration_Failed: return "Restoration_Failed";
        case Error_In_Step_Computation: return "Error_In_Step_Computation";
        case Maximum_CpuTime_Exceeded: return "Maximum_CpuTime_Exceeded";
        case Maximum_WallTime_Exceeded: return "Maximum_WallTime_Exceeded";
        case Not_Enough_Degrees_Of_Freedom: return "Not_Enough_Degrees_Of_Freedom";
        case Invalid_Problem_Definition: return "Invalid_Problem_Definition";
        case Invalid_Option: return "Invalid_Option";
        case Invalid_Number_Detected: return "Invalid_Number_Detected";
        case Unrecoverable_Exception: return "Unrecoverable_Exception";
        case NonIpopt_Exception_Thrown: return "NonIpopt_Exception_Thrown";
        case Insufficient_Memory: return "Insufficient_Memory";
        default: return "Internal_Error";
    }
}

/* The number of rows of the solver's input or output i (all are column vectors). */
static long long rows_in(casadi_int i) { return (long long) SOLVER(_sparsity_in)(i)[0]; }
static long long rows_out(casadi_int i) { return (long long) SOLVER(_sparsity_out)(i)[0]; }

static int fail(int code, const char* path, const char* message) {
    fprintf(stderr, "replan: %s: %s\n", path, message);
    return code;
}

/* Read n float64 from f into a new array (*out); 0 on success. */
static int read_doubles(FILE* f, long long n, double** out) {
    *out = malloc((size_t) (n > 0 ? n : 1) * sizeof(double));
    return *out == NULL || fread(*out, sizeof(double), (size_t) n, f) != (size_t) n;
}

int main(int argc, char** argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s INPUTS OUTPUTS\n  one NMPC re-plan: IPOPT on the NLP inputs in INPUTS, the "
                        "answer written to OUTPUTS (formats: controllers/native/replan_main.c)\n", argv[0]);
        return EXIT_INPUT;
    }
    const char *in_path = argv[1], *out_path = argv[2];
    const long long nx = rows_in(0), np = rows_in(1), ng = rows_in(4);

    FILE* in = fopen(in_path, "rb");
    if (in == NULL) return fail(EXIT_INPUT, in_path, "cannot be opened (missing or unreadable)");
    char magic[8];
    int64_t header[HEADER_WORDS];
    if (fread(magic, 1, 8, in) != 8 || memcmp(magic, "TMM3MRPI", 8) != 0
            || fread(header, sizeof(int64_t), HEADER_WORDS, in) != HEADER_WORDS) {
        fclose(in);
        return fail(EXIT_INPUT, in_path, "not a re-plan inputs file (no TMM3MRPI header)");
    }
    if (header[0] != FORMAT_VERSION) {
        fclose(in);
        return fail(EXIT_INPUT, in_path, "another version of the inputs format than this program's (2)");
    }
    if (header[1] != nx || header[2] != ng || header[3] != np) {
        fprintf(stderr, "replan: %s: sizes nx=%lld ng=%lld np=%lld, but this solver's are nx=%lld ng=%lld "
                        "np=%lld (inputs of another re-plan NLP)\n", in_path, (long long) header[1],
                (long long) header[2], (long long) header[3], nx, ng, np);
        fclose(in);
        return EXIT_INPUT;
    }
    if (header[4] != REPLAN_WARM) {
        fclose(in);
        return fail(EXIT_INPUT, in_path, REPLAN_WARM ? "a cold start's inputs (no multipliers), but this program "
                                                       "was built for a primal-dual warm start"
                                                     : "a warm start's inputs (multipliers), but this program "
                                                       "was built for a cold start");
    }
    /* the inputs in the solver's order: x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0 */
    const long long sizes[N_IN] = {nx, np, nx, nx, ng, ng, nx, ng};
    double* inputs[N_IN] = {NULL};
    const int n_given = REPLAN_WARM ? N_IN : N_IN - 2;
    int short_file = 0;
    for (int i = 0; i < n_given && !short_file; ++i) short_file = read_doubles(in, sizes[i], &inputs[i]);
    int extra = fgetc(in) != EOF;
    fclose(in);
    if (short_file) return fail(EXIT_INPUT, in_path, "shorter than its header's sizes say");
    if (extra) return fail(EXIT_INPUT, in_path, "longer than its header's sizes say");

    double* outputs[N_OUT];
    const long long out_sizes[N_OUT] = {rows_out(0), rows_out(1), rows_out(2), rows_out(3), rows_out(4),
                                        rows_out(5)};
    for (int i = 0; i < N_OUT; ++i) {
        outputs[i] = calloc((size_t) out_sizes[i], sizeof(double));
        if (outputs[i] == NULL) return fail(EXIT_SOLVER, out_path, "out of memory");
    }
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    SOLVER(_work)(&sz_arg, &sz_res, &sz_iw, &sz_w);
    const casadi_real** arg = calloc((size_t) sz_arg, sizeof(casadi_real*));
    casadi_real** res = calloc((size_t) sz_res, sizeof(casadi_real*));
    casadi_int* iw = malloc((size_t) (sz_iw > 0 ? sz_iw : 1) * sizeof(casadi_int));
    casadi_real* w = malloc((size_t) (sz_w > 0 ? sz_w : 1) * sizeof(casadi_real));
    if (arg == NULL || res == NULL || iw == NULL || w == NULL) return fail(EXIT_SOLVER, out_path, "out of memory");
    for (int i = 0; i < N_IN; ++i) arg[i] = inputs[i];  /* NULL multipliers: a cold start's zeros */
    for (int i = 0; i < N_OUT; ++i) res[i] = outputs[i];

    SOLVER(_incref)();
    const int mem = SOLVER(_checkout)();
    if (mem < 0) return fail(EXIT_SOLVER, out_path, "the solver's memory cannot be checked out");
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    const int failed = SOLVER()(arg, res, iw, w, mem);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    SOLVER(_release)(mem);
    SOLVER(_decref)();
    if (failed) return fail(EXIT_SOLVER, in_path, "the solver failed (an evaluation error in the generated code)");
    const double solve_time_s = (double) (t1.tv_sec - t0.tv_sec) + 1e-9 * (double) (t1.tv_nsec - t0.tv_nsec);
    const int success = last_status == Solve_Succeeded || last_status == Solved_To_Acceptable_Level
                        || last_status == Feasible_Point_Found;

    FILE* out = fopen(out_path, "wb");
    if (out == NULL) return fail(EXIT_OUTPUT, out_path, "cannot be written");
    const int64_t out_header[7] = {FORMAT_VERSION, nx, ng, np, (int64_t) last_status, (int64_t) last_iteration,
                                   success};
    char name[STATUS_NAME_BYTES] = {0};
    strncpy(name, status_name(last_status), STATUS_NAME_BYTES - 1);
    int bad = fwrite("TMM3MRPO", 1, 8, out) != 8 || fwrite(out_header, sizeof(int64_t), 7, out) != 7
              || fwrite(name, 1, STATUS_NAME_BYTES, out) != STATUS_NAME_BYTES
              || fwrite(&solve_time_s, sizeof(double), 1, out) != 1;
    for (int i = 0; i < N_WRITTEN && !bad; ++i)
        bad = fwrite(outputs[i], sizeof(double), (size_t) out_sizes[i], out) != (size_t) out_sizes[i];
    if (fclose(out) != 0 || bad) return fail(EXIT_OUTPUT, out_path, "writing failed (disk full?)");
    printf("%s after %lld iterations in %.6f s: final time %.6f s\n", name, (long long) last_iteration,
           solve_time_s, outputs[0][0]);
    return 0;
}
