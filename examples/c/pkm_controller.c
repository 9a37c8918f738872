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
 *   examples/c/pkm_controller [--lockstep] [--watchdog CYCLES] [--timeout S] [host] [port] [seconds] [rate_hz]
 *
 * The controller's label is taken from the built-in scenario paper-s1 ("Adaptive TSM", the
 * gains `pkm simulate` runs, pkm_controller_from_scenario). The reference is the paper
 * scenarios' trajectory T2 (pkm_trajectory_t2) made joint-space by the inverse models
 * (pkm_robot_inverse_models): the plant of `--scenario paper-s1` starts at rest on its first
 * point. The loop runs on absolute deadlines (clock_nanosleep); a late cycle is counted, not
 * hidden. With --lockstep (against `pkm plant serve --lockstep`) there is no clock: each
 * command waits for the answer to the previous one, as `pkm rt --lockstep` does.
 *
 * The link is watched: in real time, --watchdog cycles in a row (default 100, 10 ms at 10 kHz)
 * without a fresh measurement stop the loop; in lockstep, an answer that does not come within
 * --timeout seconds (default 1) does. Either way, and when the plant says it brakes or failed,
 * the controller sends STOP (the plant brakes), prints why, and exits with 1. Exit code 0 only
 * when every cycle ran on fresh measurements to the end; 2 for bad arguments.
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

/* what a lost link looks like, for the message and the exit code */
static int link_lost(double t, const char *why) {
    fprintf(stderr, "t = %.4f s: %s: the link to the plant is lost; stopping (the plant brakes)\n", t, why);
    return 0;
}

static void usage(const char *argv0) {
    fprintf(stderr, "usage: %s [--lockstep] [--watchdog CYCLES] [--timeout S] [host] [port] [seconds] [rate_hz]\n",
            argv0);
}

int main(int argc, char **argv) {
    const char *pos[4] = {"127.0.0.1", "5500", "10", "10000"};
    int npos = 0, lockstep = 0, a;
    long watchdog = 100;
    double timeout_s = 1.0;
    for (a = 1; a < argc; a++) {
        if (strcmp(argv[a], "--lockstep") == 0) {
            lockstep = 1;
        } else if (strcmp(argv[a], "--watchdog") == 0 && a + 1 < argc) {
            watchdog = atol(argv[++a]);
        } else if (strcmp(argv[a], "--timeout") == 0 && a + 1 < argc) {
            timeout_s = atof(argv[++a]);
        } else if (argv[a][0] == '-' && argv[a][1] == '-') {
            usage(argv[0]);
            return 2;
        } else if (npos < 4) {
            pos[npos++] = argv[a];
        } else {
            usage(argv[0]);
            return 2;
        }
    }
    {
    const char *host = pos[0];
    int port = atoi(pos[1]);
    double seconds = atof(pos[2]);
    double rate = atof(pos[3]);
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
    long k, late = 0, stale = 0, stale_run = 0, samples = 0;
    uint32_t seq = 0;
    uint64_t used_tick = 0, t0;
    bool adaptive = false;
    int sock, ok = 1, i, started = 0;
    ssize_t n;

    if (!(rate > 0.0) || !(seconds > 0.0) || port <= 0 || port > 65535 || watchdog < 1 || !(timeout_s > 0.0)) {
        usage(argv[0]);
        return 2;
    }
    crc_init();
    /* set-up, outside the loop: every allocation of pkm happens here */
    if (!check(pkm_robot_builtin("veloce", &robot), "robot") ||
        !check(pkm_controller_from_scenario(robot, "paper-s1", "Adaptive TSM", ts, &ctrl), "controller") ||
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

    /* START: the plant resets to rest on the reference's first point and answers RESET. Sent
     * again every 100 ms (a plant still starting up), for up to 5 s. */
    tv.tv_sec = 0;
    tv.tv_usec = 100000;
    setsockopt(sock, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    t0 = now_ns();
    while (!started && now_ns() - t0 < 5000000000u) {
        send(sock, buf, encode_command(buf, CMD_START, session, seq++, 0, zero), 0);
        while ((n = recv(sock, buf, sizeof buf, 0)) >= 0 || errno == EINTR) {
            if (n > 0 && decode_measurement(buf, n, session, &latest) && (latest.flags & MEAS_RESET)) {
                started = 1;
                break;
            }
        }
        if (!started && errno == ECONNREFUSED) { /* nobody listens yet: wait before asking again */
            struct timespec pause = {0, 100000000L};
            nanosleep(&pause, NULL);
        }
    }
    if (!started) {
        fprintf(stderr, "no answer from the plant at %s:%d within 5 s (is `pkm plant serve` running?)\n", host, port);
        return 1;
    }
    fprintf(stderr, "session started with the plant at %s:%d (%s)\n", host, port, lockstep ? "lockstep" : "real time");
    used_tick = latest.tick;
    seq--; /* the last START's number: the commands continue from it */
    /* lockstep: every answer is awaited for at most the timeout */
    tv.tv_sec = (time_t)timeout_s;
    tv.tv_usec = (suseconds_t)((timeout_s - (double)tv.tv_sec) * 1e6);
    setsockopt(sock, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);

    clock_gettime(CLOCK_MONOTONIC, &deadline);
    for (k = 0; k < steps; k++) {
        double t = (double)k * ts;
        double x_d[N], xd_d[N], xdd_d[N], q_d[N], qd_d[N], qdd_d[N];
        int fresh = 0;

        if (lockstep) {
            /* no clock: the answer to the previous command is this cycle's measurement */
            if (k > 0) {
                for (;;) {
                    n = recv(sock, buf, sizeof buf, 0);
                    if (n < 0 && errno == EINTR) continue;
                    if (n < 0) break;
                    if (decode_measurement(buf, n, session, &m) && m.ack == seq) break;
                }
                if (n < 0) {
                    char why[96];
                    snprintf(why, sizeof why, "no answer to command %u within %.3f s", (unsigned)seq, timeout_s);
                    ok = link_lost(t, why);
                    break;
                }
                latest = m;
            }
            fresh = 1;
        } else {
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
                    if (m.tick > used_tick) fresh = 1;
                    latest = m;
                }
            }
        }
        if (latest.flags & (MEAS_BRAKE | MEAS_FAULT)) {
            fprintf(stderr, "t = %.4f s: the plant %s: stopping\n", t,
                    latest.flags & MEAS_FAULT ? "reports a fault" : "is braking (commands came too late)");
            ok = 0;
            break;
        }
        /* the watchdog: a plant that went silent (stopped, crashed, the network) is never
         * controlled on an old measurement for more than `watchdog` cycles */
        if (!fresh && k > 0) {
            stale++;
            if (++stale_run >= watchdog) {
                char why[96];
                snprintf(why, sizeof why, "no fresh measurement for %ld cycles (%.1f ms)", stale_run,
                         (double)stale_run * ts * 1e3);
                ok = link_lost(t, why);
                break;
            }
        } else {
            stale_run = 0;
        }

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
    if (ok && k != steps) fprintf(stderr, "stopped after %ld of %ld cycles\n", k, steps);
    if (!(ok && k == steps)) fprintf(stderr, "the run did not complete: exit code 1\n");
    return ok && k == steps ? 0 : 1;
    }
}
