// C++17 test program of pkm's C ABI (compiled with -std=c++17 -Wall -Wextra -Werror -pedantic
// by crates/pkm-ffi/tests/c_programs.rs): the handles owned by std::unique_ptr, the same input
// and output as step_compare.c (bit patterns of the step inputs on stdin, of the torques and
// the final estimates on stdout).
#include "pkm.h"

#include <array>
#include <cinttypes>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <iostream>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>

namespace {

constexpr std::size_t kJoints = 4;

struct RobotDeleter {
    void operator()(PkmRobot *r) const { pkm_robot_free(r); }
};
struct ControllerDeleter {
    void operator()(PkmController *c) const { pkm_controller_free(c); }
};
using Robot = std::unique_ptr<PkmRobot, RobotDeleter>;
using Controller = std::unique_ptr<PkmController, ControllerDeleter>;

void check(PkmStatus status, const char *what) {
    if (status != PKM_STATUS_OK) {
        throw std::runtime_error(std::string(what) + ": " + pkm_status_name(status) + ": " + pkm_last_error());
    }
}

double read_bits() {
    std::string word;
    if (!(std::cin >> word)) {
        throw std::runtime_error("malformed input");
    }
    const std::uint64_t bits = std::stoull(word, nullptr, 16);
    double v;
    std::memcpy(&v, &bits, sizeof v);
    return v;
}

void print_bits(double v) {
    std::uint64_t bits;
    std::memcpy(&bits, &v, sizeof bits);
    std::printf(" %016" PRIx64, bits);
}

}  // namespace

int main() {
    try {
        PkmRobot *raw_robot = nullptr;
        check(pkm_robot_builtin("veloce", &raw_robot), "load veloce");
        const Robot robot(raw_robot);
        PkmController *raw_ctrl = nullptr;
        check(pkm_controller_new(robot.get(), "controller = \"adaptive-tsm\"\nk1 = 1000.0\nxi = { m_p = 1.5, I_a = 0.015 }",
                                 1e-4, &raw_ctrl),
              "create adaptive-tsm");
        const Controller ctrl(raw_ctrl);
        const char *law = nullptr;
        check(pkm_controller_law(ctrl.get(), &law), "law");
        std::printf("law %s\n", law);

        // one error path in C++ too: NaN in the reference leaves the torque untouched
        std::array<double, kJoints> home{0.0, 0.0, -0.55, 0.0}, q{}, zero{}, tau{};
        check(pkm_robot_ik(robot.get(), home.data(), kJoints, q.data()), "ik");
        std::array<double, kJoints> nan_qd = zero;
        nan_qd[1] = std::numeric_limits<double>::quiet_NaN();
        tau.fill(7.0);
        const PkmStatus st = pkm_controller_step(ctrl.get(), 0.0, q.data(), zero.data(), q.data(), nan_qd.data(),
                                                 zero.data(), home.data(), nullptr, kJoints, tau.data());
        if (st != PKM_STATUS_NON_FINITE || tau[0] != 7.0 || std::strlen(pkm_last_error()) == 0) {
            std::fprintf(stderr, "FAIL NaN reference: %s\n", pkm_status_name(st));
            return 1;
        }
        std::printf("error NaN reference: %s: %s\n", pkm_status_name(st), pkm_last_error());
        check(pkm_controller_reset(ctrl.get()), "reset");

        long steps = 0;
        if (!(std::cin >> steps)) {
            throw std::runtime_error("no step count on stdin");
        }
        for (long k = 0; k < steps; ++k) {
            const double t = read_bits();
            std::array<std::array<double, kJoints>, 6> in{};
            for (auto &v : in) {
                for (auto &x : v) {
                    x = read_bits();
                }
            }
            int has_yd = 0;
            std::cin >> has_yd;
            std::array<double, kJoints * 4> yd{};
            if (has_yd != 0) {
                for (auto &y : yd) {
                    y = read_bits();
                }
            }
            check(pkm_controller_step(ctrl.get(), t, in[0].data(), in[1].data(), in[2].data(), in[3].data(),
                                      in[4].data(), in[5].data(), has_yd != 0 ? yd.data() : nullptr, kJoints,
                                      tau.data()),
                  "step");
            std::printf("tau");
            for (const double v : tau) {
                print_bits(v);
            }
            std::printf("\n");
        }
        std::array<double, 4> theta{};
        bool adaptive = false;
        check(pkm_controller_estimates(ctrl.get(), theta.data(), theta.size(), &adaptive), "estimates");
        std::printf("theta");
        for (const double v : theta) {
            print_bits(v);
        }
        std::printf("\nadaptive %d\ndone\n", adaptive ? 1 : 0);
        return 0;
    } catch (const std::exception &e) {
        std::fprintf(stderr, "FAIL %s\n", e.what());
        return 1;
    }
}
