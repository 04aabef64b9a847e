# Builds libame_falcon.so, the ctypes shim for the nifalcon backend.
# Needs libnifalcon (https://github.com/libnifalcon/libnifalcon) installed with its headers.
PREFIX ?= /usr/local
CXXFLAGS ?= -O2 -fPIC -Wall
libame_falcon.so: ame_falcon.cpp
	$(CXX) $(CXXFLAGS) -shared -I$(PREFIX)/include -o $@ $< -L$(PREFIX)/lib -lnifalcon
clean:
	rm -f libame_falcon.so
