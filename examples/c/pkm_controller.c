/* A complete controller process in C: pkm's adaptive TSM (the paper's controller, Table II
 * gains) drives a plant over pkm's UDP protocol (docs/protocol.md) — `pkm plant serve`, or a
 * bridge to real drives that speaks the same datagrams.
 *
 * This is the pattern of a robot bridge, of a Simulink S-function's mdlOutputs and of a
 * ros2_control controller's update() (docs/embedding.md): create the robot and the controller
 * once, then per cycle read the measurement, make the reference, call pkm_controller_step,
 * write the torque.
 *
 *   cargo build --release -p pkm-ffi -p pkm-cli
 *   make -C examples/c
 *   target/release/pkm plant serve --scenario paper-s1        # terminal 1 (the plant)
 *   examples/c/pkm_controller 127.0.0.1 5500 10 10000          # terminal 2: host port seconds Hz
 *
 * The reference is the paper scenarios' trajectory T2 (pkm_trajectory_t2) made joint-space by
 * the inverse models (pkm_robot_inverse_models): the plant of `--scenario paper-s1` starts at
 * rest on its first point. The loop runs on absolute deadlines (clock_nanosleep); a late cycle
 * is counted, not hidden. Exit code 0 when the run completed, 1 otherwise.
 */
#define _XOPEN_SOURCE 700

#include "pkm.h"

#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <time.h>
#include <unistd.h>

#define N 4
#define CMD_LEN (36 + 8 * N)
#define MEAS_LEN (44 + 16 * N)
#define KIND_COMMAND 1
#define KIND_MEASUREMENT 2
#define CMD_START 0x01
#define CMD_STOP 0x02
#define MEAS_BRAKE 0x01
#define MEAS_FAULT 0x02
#define MEAS_RESET 0x04

/* ---- the wire format of docs/protocol.md: little-endian integers and doubles, CRC-32 ---- */

static uint32_t crc_table[256];

static void crc_init(void) {
    uint32_t i, k, c;
    for (i = 0; i < 256; i++) {
        c = i;
        for (k = 0; k < 8; k++) {
            c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
        }
        crc_table[i] = c;
    }
}

static uint32_t crc32(const uint8_t *p, size_t n) {
    uint32_t c = 0xFFFFFFFFu;
    size_t i;
    for (i = 0; i < n; i++) {
        c = crc_table[(c ^ p[i]) & 0xFF] ^ (c >> 8);
    }
    return c ^ 0xFFFFFFFFu;
}

static void put_u32(uint8_t *p, uint32_t v) {
    int i;
    for (i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}
static void put_u64(uint8_t *p, uint64_t v) {
    int i;
    for (i = 0; i < 8; i++) p[i] = (uint8_t)(v >> (8 * i));
}
static void put_f64(uint8_t *p, double x) {
    uint64_t v;
    memcpy(&v, &x, 8);
    put_u64(p, v);
}
static uint32_t get_u32(const uint8_t *p) {
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}
static uint64_t get_u64(const uint8_t *p) {
    return (uint64_t)get_u32(p) | (uint64_t)get_u32(p + 4) << 32;
}
static double get_f64(const uint8_t *p) {
    uint64_t v = get_u64(p);
    double x;
    memcpy(&x, &v, 8);
    return x;
}

static uint64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

static size_t encode_command(uint8_t *b, uint8_t flags, uint32_t session, uint32_t seq, uint64_t ack_tick,
                             const double *tau) {
    int i;
    memcpy(b, "PKMR", 4);
    b[4] = 1;
    b[5] = KIND_COMMAND;
    b[6] = N;
    b[7] = flags;
    put_u32(b + 8, session);
    put_u32(b + 12, seq);
    put_u64(b + 16, now_ns());
    put_u64(b + 24, ack_tick);
    for (i = 0; i < N; i++) put_f64(b + 32 + 8 * i, tau[i]);
    put_u32(b + 32 + 8 * N, crc32(b, 32 + 8 * N));
    return CMD_LEN;
}

struct measurement {
    uint8_t flags;
    uint32_t ack;
    uint64_t tick;
    double q[N], qd[N];
};

/* 1 if `b` is a valid measurement of `session` (the checks of docs/protocol.md, in order) */
static int decode_measurement(const uint8_t *b, ssize_t n, uint32_t session, struct measurement *m) {
    int i;
    if (n != MEAS_LEN || memcmp(b, "PKMR", 4) != 0 || b[4] != 1 || b[5] != KIND_MEASUREMENT || b[6] != N) return 0;
    if (get_u32(b + 40 + 16 * N) != crc32(b, 40 + 16 * N)) return 0;
    if (get_u32(b + 8) != session) return 0;
    m->flags = b[7];
    m->ack = get_u32(b + 24);
    m->tick = get_u64(b + 32);
    for (i = 0; i < N; i++) {
        m->q[i] = get_f64(b + 40 + 8 * i);
        m->qd[i] = get_f64(b + 40 + 8 * N + 8 * i);
        if (!isfinite(m->q[i]) || !isfinite(m->qd[i])) return 0;
    }
    return 1;
}

static int check(PkmStatus st, const char *what) {
    if (st != PKM_STATUS_OK) {
        fprintf(stderr, "%s: %s: %s\n", what, pkm_status_name((int)st), pkm_last_error());
        return 0;
    }
    return 1;
}

int main(int argc, char **argv) {
    const char *host = argc > 1 ? argv[1] : "127.0.0.1";
    int port = argc > 2 ? atoi(argv[2]) : 5500;
    double seconds = argc > 3 ? atof(argv[3]) : 10.0;
    double rate = argc > 4 ? atof(argv[4]) : 10000.0;
    const double ts = 1.0 / rate;
    const long steps = (long)(seconds * rate + 0.5);
    const uint32_t session = 0xC0DE0000u ^ (uint32_t)getpid();
    PkmRobot *robot = NULL;
    PkmController *ctrl = NULL;
    PkmTrajectory *traj = NULL;
    struct sockaddr_in plant;
    struct timespec deadline;
    struct timeval tv;
    uint8_t buf[512];
    double zero[N] = {0.0, 0.0, 0.0, 0.0}, tau[N], theta[4];
    double err2 = 0.0, err_max = 0.0;
    struct measurement m, latest;
    long k, late = 0, stale = 0, samples = 0;
    uint32_t seq = 0;
    uint64_t used_tick = 0;
    bool adaptive = false;
    int sock, ok = 1, i;
    ssize_t n;

    if (!(rate > 0.0) || !(seconds > 0.0)) {
        fprintf(stderr, "usage: %s [host] [port] [seconds] [rate_hz]\n", argv[0]);
        return 2;
    }
    crc_init();
    /* set-up, outside the loop: every allocation of pkm happens here */
    if (!check(pkm_robot_builtin("veloce", &robot), "robot") ||
        !check(pkm_controller_new(robot,
                                  "controller = \"adaptive-tsm\"\n"
                                  "beta = 0.004\ngamma = 1.25\nrho = 0.75\nk1 = 1000.0\nk2 = 35.0\n"
                                  "k3 = 20.0\nk4 = 1.0\nxi = { m_p = 1.5, I_a = 0.015 }\n",
                                  ts, &ctrl),
               "controller") ||
        !check(pkm_trajectory_t2(0.1, 0.1, 0.025, -0.55, M_PI / 4.0, 1.0, 2.0, &traj), "trajectory")) {
        return 2;
    }

    sock = socket(AF_INET, SOCK_DGRAM, 0);
    memset(&plant, 0, sizeof plant);
    plant.sin_family = AF_INET;
    plant.sin_port = htons((uint16_t)port);
    if (sock < 0 || inet_pton(AF_INET, host, &plant.sin_addr) != 1 ||
        connect(sock, (struct sockaddr *)&plant, sizeof plant) != 0) {
        fprintf(stderr, "cannot reach the plant at %s:%d: %s\n", host, port, strerror(errno));
        return 2;
    }

    /* START: the plant resets to rest on the reference's first point and answers RESET */
    tv.tv_sec = 2;
    tv.tv_usec = 0;
    setsockopt(sock, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    send(sock, buf, encode_command(buf, CMD_START, session, seq, 0, zero), 0);
    do {
        n = recv(sock, buf, sizeof buf, 0);
        if (n < 0) {
            fprintf(stderr, "no answer from the plant at %s:%d (is `pkm plant serve` running?)\n", host, port);
            return 1;
        }
    } while (!decode_measurement(buf, n, session, &latest) || !(latest.flags & MEAS_RESET));
    used_tick = latest.tick;

    clock_gettime(CLOCK_MONOTONIC, &deadline);
    for (k = 0; k < steps; k++) {
        double t = (double)k * ts;
        double x_d[N], xd_d[N], xdd_d[N], q_d[N], qd_d[N], qdd_d[N];
        int fresh = 0;

        /* wait for this cycle's deadline (absolute: lateness does not accumulate) */
        deadline.tv_nsec += (long)(ts * 1e9);
        while (deadline.tv_nsec >= 1000000000L) {
            deadline.tv_nsec -= 1000000000L;
            deadline.tv_sec++;
        }
        if (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &deadline, NULL) != 0) break;
        {
            struct timespec now;
            clock_gettime(CLOCK_MONOTONIC, &now);
            if ((now.tv_sec - deadline.tv_sec) * 1000000000L + (now.tv_nsec - deadline.tv_nsec) > (long)(ts * 1e9)) {
                late++;
            }
        }

        /* the freshest measurement (answers to the previous commands), without blocking */
        while ((n = recv(sock, buf, sizeof buf, MSG_DONTWAIT)) > 0) {
            if (decode_measurement(buf, n, session, &m) && m.tick >= latest.tick) {
                latest = m;
                fresh = 1;
            }
        }
        if (latest.flags & (MEAS_BRAKE | MEAS_FAULT)) {
            fprintf(stderr, "t = %.4f s: the plant %s: stopping\n", t,
                    latest.flags & MEAS_FAULT ? "reports a fault" : "is braking (commands came too late)");
            ok = 0;
            break;
        }
        if (!fresh && k > 0) stale++;

        /* the reference at t, in joint space */
        if (!check(pkm_trajectory_sample(traj, t, N, x_d, xd_d, xdd_d), "reference") ||
            !check(pkm_robot_inverse_models(robot, x_d, xd_d, xdd_d, N, q_d, qd_d, qdd_d), "reference")) {
            ok = 0;
            break;
        }

        /* the control law: no allocation, no lock */
        if (!check(pkm_controller_step(ctrl, t, latest.q, latest.qd, q_d, qd_d, qdd_d, x_d, NULL, N, tau), "step")) {
            ok = 0;
            break;
        }
        used_tick = latest.tick;
        send(sock, buf, encode_command(buf, 0, session, ++seq, used_tick, tau), 0);

        if (t >= 2.0) { /* tracking after the start-up ramp */
            for (i = 0; i < N; i++) {
                double e = latest.q[i] - q_d[i];
                err2 += e * e;
                if (fabs(e) > err_max) err_max = fabs(e);
            }
            samples++;
        }
    }
    send(sock, buf, encode_command(buf, CMD_STOP, session, ++seq, used_tick, zero), 0);
    close(sock);

    check(pkm_controller_estimates(ctrl, theta, 4, &adaptive), "estimates");
    printf("cycles %ld of %ld at %.0f Hz, late %ld, without a fresh measurement %ld\n", k, steps, rate, late, stale);
    if (samples > 0) {
        printf("joint error after t = 2 s: RMS %.4f deg, max %.4f deg (measurement vs reference of the same cycle)\n",
               sqrt(err2 / (double)(samples * N)) * 180.0 / M_PI, err_max * 180.0 / M_PI);
    }
    if (adaptive) printf("estimates: m_p = %.4f kg, I_a = %.5f kg m^2\n", theta[0], theta[2]);
    pkm_trajectory_free(traj);
    pkm_controller_free(ctrl);
    pkm_robot_free(robot);
    return ok && k == steps ? 0 : 1;
}
