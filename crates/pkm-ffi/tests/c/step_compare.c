/* C99 test program of pkm's C ABI (compiled with -std=c99 -Wall -Wextra -Werror -pedantic by
 * crates/pkm-ffi/tests/c_programs.rs).
 *
 * 1. Checks the error paths: null pointers, wrong lengths, NaN inputs, bad configurations and
 *    robots each give their status code and a message, and leave the outputs untouched.
 * 2. Reads steps from stdin (one line per control step: the bit patterns of t, q, q̇, q_d,
 *    q̇_d, q̈_d, X_d as 16-digit hex, a flag, and Y_d when the flag is 1), steps an adaptive
 *    TSM through the C ABI and prints the bit patterns of each torque and of the final
 *    estimates, for the Rust test to compare with the Rust controller bit for bit.
 */
#include "pkm.h"

#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define N 4

static int failures = 0;

static void expect(PkmStatus got, PkmStatus want, const char *what) {
    if (got != want) {
        fprintf(stderr, "FAIL %s: got %s, want %s (%s)\n", what, pkm_status_name((int)got),
                pkm_status_name((int)want), pkm_last_error());
        failures++;
    } else if (want != PKM_STATUS_OK && strlen(pkm_last_error()) == 0) {
        fprintf(stderr, "FAIL %s: no message\n", what);
        failures++;
    } else if (want != PKM_STATUS_OK) {
        printf("error %s: %s: %s\n", what, pkm_status_name((int)got), pkm_last_error());
    }
}

static double read_bits(FILE *f, int *ok) {
    char word[32];
    double v = 0.0;
    uint64_t bits;
    if (fscanf(f, "%31s", word) != 1) {
        *ok = 0;
        return 0.0;
    }
    bits = (uint64_t)strtoull(word, NULL, 16);
    memcpy(&v, &bits, sizeof v);
    return v;
}

static void print_bits(double v) {
    uint64_t bits;
    memcpy(&bits, &v, sizeof bits);
    printf(" %016" PRIx64, bits);
}

static void error_paths(const PkmRobot *robot, PkmController *ctrl) {
    double zero[N] = {0.0, 0.0, 0.0, 0.0};
    double home[N] = {0.0, 0.0, -0.55, 0.0};
    double q[N], tau[N] = {7.0, 7.0, 7.0, 7.0};
    double nan_q[N];
    double far[N] = {1.0, 0.0, -0.55, 0.0};
    PkmRobot *bad_robot = NULL;
    PkmController *bad_ctrl = NULL;
    size_t dof = 0;
    int i;

    expect(pkm_robot_dof(robot, &dof), PKM_STATUS_OK, "dof");
    if (dof != N) {
        fprintf(stderr, "FAIL dof = %zu\n", dof);
        failures++;
    }
    expect(pkm_robot_ik(robot, home, N, q), PKM_STATUS_OK, "ik at home");
    memcpy(nan_q, q, sizeof q);
    nan_q[2] = NAN;

    expect(pkm_robot_builtin("nonesuch", &bad_robot), PKM_STATUS_INVALID_ARGUMENT, "unknown robot");
    expect(pkm_robot_builtin(NULL, &bad_robot), PKM_STATUS_NULL_POINTER, "null robot name");
    expect(pkm_robot_from_toml("name = 3", &bad_robot), PKM_STATUS_INVALID_ARGUMENT, "bad robot toml");
    expect(pkm_controller_new(robot, "controller = \"nonesuch\"", 1e-4, &bad_ctrl),
           PKM_STATUS_INVALID_ARGUMENT, "unknown law");
    expect(pkm_controller_new(robot, "controller = \"adaptive-tsm\"\nk1 = -1.0", 1e-4, &bad_ctrl),
           PKM_STATUS_INVALID_ARGUMENT, "negative gain");
    expect(pkm_controller_new(robot, "controller = \"pd\"", 0.0, &bad_ctrl), PKM_STATUS_INVALID_ARGUMENT,
           "zero sample time");
    expect(pkm_controller_new(NULL, "controller = \"pd\"", 1e-4, &bad_ctrl), PKM_STATUS_NULL_POINTER,
           "null robot");
    if (bad_robot != NULL || bad_ctrl != NULL) {
        fprintf(stderr, "FAIL a failed create wrote its handle\n");
        failures++;
    }
    expect(pkm_robot_ik(robot, far, N, q), PKM_STATUS_KINEMATICS, "unreachable pose");
    expect(pkm_robot_ik(robot, home, 3, q), PKM_STATUS_WRONG_LENGTH, "ik with n = 3");
    expect(pkm_controller_step(ctrl, 0.0, q, zero, q, zero, zero, home, NULL, 3, tau), PKM_STATUS_WRONG_LENGTH,
           "step with n = 3");
    expect(pkm_controller_step(ctrl, 0.0, NULL, zero, q, zero, zero, home, NULL, N, tau), PKM_STATUS_NULL_POINTER,
           "step with null q");
    expect(pkm_controller_step(NULL, 0.0, q, zero, q, zero, zero, home, NULL, N, tau), PKM_STATUS_NULL_POINTER,
           "step with null controller");
    expect(pkm_controller_step(ctrl, 0.0, nan_q, zero, q, zero, zero, home, NULL, N, tau), PKM_STATUS_NON_FINITE,
           "step with NaN q");
    expect(pkm_controller_step(ctrl, NAN, q, zero, q, zero, zero, home, NULL, N, tau), PKM_STATUS_NON_FINITE,
           "step with NaN t");
    for (i = 0; i < N; i++) {
        if (tau[i] != 7.0) {
            fprintf(stderr, "FAIL a failed step wrote the torque\n");
            failures++;
        }
    }
    if (strcmp(pkm_status_name(99), "PKM_STATUS_UNKNOWN") != 0) {
        fprintf(stderr, "FAIL status name of 99\n");
        failures++;
    }
    pkm_robot_free(NULL);
    pkm_controller_free(NULL);
}

int main(void) {
    PkmRobot *robot = NULL;
    PkmController *ctrl = NULL;
    const char *law = NULL;
    double theta[4] = {0.0, 0.0, 0.0, 0.0};
    bool adaptive = false;
    long steps = 0, k;
    int ok = 1;

    if (pkm_abi_version() != PKM_ABI_VERSION) {
        fprintf(stderr, "FAIL ABI version %u, header %u\n", pkm_abi_version(), (unsigned)PKM_ABI_VERSION);
        return 1;
    }
    expect(pkm_robot_builtin("veloce", &robot), PKM_STATUS_OK, "load veloce");
    /* the paper's adaptive TSM, Table II gains (the defaults), at 10 kHz */
    expect(pkm_controller_new(robot, "controller = \"adaptive-tsm\"\nk1 = 1000.0\nxi = { m_p = 1.5, I_a = 0.015 }",
                              1e-4, &ctrl),
           PKM_STATUS_OK, "create adaptive-tsm");
    if (robot == NULL || ctrl == NULL) {
        return 1;
    }
    expect(pkm_controller_law(ctrl, &law), PKM_STATUS_OK, "law");
    printf("law %s\n", law);
    error_paths(robot, ctrl);
    /* the failed steps above changed nothing, but start from the initial state anyway */
    expect(pkm_controller_reset(ctrl), PKM_STATUS_OK, "reset");

    if (scanf("%ld", &steps) != 1) {
        fprintf(stderr, "FAIL no step count on stdin\n");
        return 1;
    }
    for (k = 0; k < steps && ok; k++) {
        double t, in[6][N], yd[N * 4], tau[N];
        int i, j, has_yd;
        PkmStatus st;
        t = read_bits(stdin, &ok);
        for (i = 0; i < 6; i++) {
            for (j = 0; j < N; j++) {
                in[i][j] = read_bits(stdin, &ok);
            }
        }
        if (scanf("%d", &has_yd) != 1) {
            ok = 0;
            break;
        }
        if (has_yd) {
            for (i = 0; i < N * 4; i++) {
                yd[i] = read_bits(stdin, &ok);
            }
        }
        st = pkm_controller_step(ctrl, t, in[0], in[1], in[2], in[3], in[4], in[5], has_yd ? yd : NULL, N, tau);
        if (st != PKM_STATUS_OK) {
            fprintf(stderr, "FAIL step %ld: %s: %s\n", k, pkm_status_name((int)st), pkm_last_error());
            return 1;
        }
        printf("tau");
        for (i = 0; i < N; i++) {
            print_bits(tau[i]);
        }
        printf("\n");
    }
    if (!ok) {
        fprintf(stderr, "FAIL malformed input\n");
        return 1;
    }
    expect(pkm_controller_estimates(ctrl, theta, 4, &adaptive), PKM_STATUS_OK, "estimates");
    expect(pkm_controller_estimates(ctrl, theta, 3, &adaptive), PKM_STATUS_WRONG_LENGTH, "estimates, len 3");
    printf("theta");
    for (k = 0; k < 4; k++) {
        print_bits(theta[k]);
    }
    printf("\nadaptive %d\n", adaptive ? 1 : 0);
    pkm_controller_free(ctrl);
    pkm_robot_free(robot);
    if (failures != 0) {
        fprintf(stderr, "%d failures\n", failures);
        return 1;
    }
    printf("done\n");
    return 0;
}
