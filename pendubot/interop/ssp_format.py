"""The SSP 1.0 archives we write and read: namespaces and names, and the checks of validate_ssp / validate_ssd (the
schema, the inline parameter sets, what libcosim needs beyond the schema) on the bytes of SystemStructure.ssd.

Schema validation: fmpy's read_ssd validates SystemStructure.ssd against SystemStructureDescription.xsd, but
that schema admits the content of ssd:ParameterValues as lax xs:any (XML Schema 1.0 cannot say more), so the
inline ssv:ParameterSet would go unchecked; validate_ssd also validates each of them against
SystemStructureParameterValues.xsd. The SSD is read once from the archive (ssp_archive.SspArchive, which checks
the archive's paths and sizes first), and the element tree that was validated is the one returned, so the
document that is used is the document that was checked.
"""
from lxml import etree

from pendubot.cosim.scenario import ScenarioError
from pendubot.errors import one_line

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
PB_NS = "urn:pendubot-lqg:ssp-scenario:1"
NSMAP = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS, "osp": OSP_NS}
OSP_ANNOTATION = "com.opensimulationplatform"
PB_ANNOTATION = "org.pendubot.scenario"
SSD_NAME = "SystemStructure.ssd"
FMU_TYPE = "application/x-fmu-sharedlibrary"
PARAMETER_SET_TYPE = "application/x-ssp-parameter-set"
PARAMETER_SET_NAME = "values"   # every component's inline set: a tool that applies one named set applies them all
SETTABLE = ("parameter", "input")         # what libcosim's SSP loader applies (it warns about and skips the rest)
CONNECTOR_KINDS = ("input", "output", "parameter", "calculatedParameter")
CONNECTOR_TYPES = ("Real", "Integer", "Boolean", "String")   # libcosim aborts on Enumeration connectors


def qname(prefix, tag):
    return f"{{{NSMAP.get(prefix, PB_NS if prefix == 'pb' else prefix)}}}{tag}"


def validate_ssp(ssp_file, limits=None):
    """Validate an .ssp archive; return the root element of its SystemStructure.ssd, parsed from the very bytes
    that were validated. The archive's paths, links and sizes are checked first (ssp_archive.SspArchive)."""
    from pendubot.interop.ssp_archive import SspArchive
    with SspArchive(ssp_file, limits) as archive:
        return validate_ssd(archive, archive.read(archive.resolve(SSD_NAME, "the system structure")))


def validate_ssd(archive, ssd_bytes):
    """The root element of ssd_bytes (SystemStructure.ssd of `archive`, an SspArchive) after: the SSP 1.0 schema
    (SystemStructureDescription.xsd, as fmpy's read_ssd checks it), every inline ssv:ParameterSet against
    SystemStructureParameterValues.xsd (the SSD schema admits them as lax xs:any), and what libcosim needs beyond
    the schema: the OSP FixedStepAlgorithm annotation and a type on every connector. The XML parser reads the
    bytes, so the encoding the document declares (or its byte order mark) is honoured. Raises ScenarioError."""
    ssp_file = archive.path
    root = parse_xml(ssd_bytes, f"{ssp_file}: {SSD_NAME}")
    try:
        validate_tree(root, "SystemStructureDescription.xsd")
    except Exception as exc:
        raise ScenarioError(f"{ssp_file}: not a valid SSP 1.0 archive: {one_line(exc)}") from None
    for pset in root.iterfind(".//ssd:ParameterValues/ssv:ParameterSet", NSMAP):
        try:
            validate_tree(etree.fromstring(etree.tostring(pset)), "SystemStructureParameterValues.xsd")
        except Exception as exc:
            raise ScenarioError(f"{ssp_file}: inline parameter set {pset.get('name')!r} is not a valid "
                                f"ssv:ParameterSet: {one_line(exc)}") from None
    for connector in root.iterfind(".//ssd:Connector", NSMAP):
        if not any(connector.find(f"ssc:{t}", NSMAP) is not None for t in CONNECTOR_TYPES + ("Enumeration",)):
            raise ScenarioError(f"{ssp_file}: connector {connector.get('name')!r} has no type element "
                                "(ssc:Real, ssc:Integer, ...); libcosim requires one")
    if osp_step(root) is None:
        raise ScenarioError(f"{ssp_file}: no OSP FixedStepAlgorithm annotation (ssd:DefaultExperiment/"
                            "ssd:Annotations/ssc:Annotation type=\"com.opensimulationplatform\"); libcosim needs it")
    return root


def parse_xml(data, where):
    """The root element of an XML document given as bytes (its declared encoding or BOM honoured; no entities
    resolved, no network), or ScenarioError."""
    parser = etree.XMLParser(resolve_entities=False, no_network=True, huge_tree=False)
    try:
        return etree.fromstring(data, parser)
    except etree.XMLSyntaxError as exc:
        raise ScenarioError(f"{where}: not well-formed XML: {exc}") from None


def validate_tree(root, schema_file):
    """fmpy's validate_tree (the SSP 1.0 schemas fmpy ships); raises with the schema's messages."""
    from fmpy.ssp.ssd import validate_tree as fmpy_validate_tree
    fmpy_validate_tree(root, schema_file)



def osp_step(root):
    for ann in root.iterfind("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation", NSMAP):
        if ann.get("type") == OSP_ANNOTATION:
            algo = ann.find("osp:Algorithm/osp:FixedStepAlgorithm", NSMAP)
            if algo is not None and algo.get("baseStepSize") is not None:
                return float(algo.get("baseStepSize"))
    return None
