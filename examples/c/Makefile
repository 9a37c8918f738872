# Builds the example controller process against pkm's C ABI (static library).
#   cargo build --release -p pkm-ffi      # target/release/libpkm_ffi.a
#   make -C examples/c
ROOT    ?= ../..
PROFILE ?= release
CC      ?= cc
CFLAGS  ?= -std=c99 -O2 -Wall -Wextra -Werror -pedantic
LIB      = $(ROOT)/target/$(PROFILE)/libpkm_ffi.a
# what a Rust static library needs on Linux (`rustc --print native-static-libs`)
LDLIBS   = -lgcc_s -lutil -lrt -lpthread -lm -ldl

pkm_controller: pkm_controller.c $(ROOT)/include/pkm.h $(LIB)
	$(CC) $(CFLAGS) -I$(ROOT)/include -o $@ pkm_controller.c $(LIB) $(LDLIBS)

clean:
	rm -f pkm_controller

.PHONY: clean
